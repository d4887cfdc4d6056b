"""The vehicle simulator of cfc: the dynamics node of one front-steered vehicle."""
