"""Tools of cfc outside the nodes: recording, bags, orchestration, metrics and plots."""
