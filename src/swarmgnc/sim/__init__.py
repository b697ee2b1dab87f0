"""The simulator: compiled fast loops per robot kind and the multi-rate engine."""
