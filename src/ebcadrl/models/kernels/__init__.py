"""Hand-written kernels, compiled on first use, for the paths that torch.compile leaves slow."""
