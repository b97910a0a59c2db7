"""Independent Python (JAX, Dr.Jit) cross-check of the sssfit BSSRDF models; see crosscheck/README.md."""
