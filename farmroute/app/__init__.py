"""The application layer: one module per command's use case, called by the command line and by
tests. It takes plain values (paths, names, numbers), raises farmroute's errors, and knows
nothing of flags or terminals (progress arrives through callbacks)."""
