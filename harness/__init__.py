"""mc-harness: statistical tests of Monte Carlo estimators on OpenCL (PoCL)."""
__version__ = "0.1.0"
