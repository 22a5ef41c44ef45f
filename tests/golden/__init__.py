"""Golden fingerprints of kernels' outputs (fingerprints.py, fingerprints.toml, regenerate.py)."""
