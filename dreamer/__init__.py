"""NODA-Dreamer: DreamerV1 in PyTorch with a pluggable RSSM cell (GRU, neural ODE)."""
