"""What every cfc node shares: main, parameters, QoS, conversions, topics, message builders."""
