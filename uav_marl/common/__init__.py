"""What every layer uses and nothing of the model: errors, paths, threads, locks, the memory
budget, the seed ranges."""
