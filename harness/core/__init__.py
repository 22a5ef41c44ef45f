"""The shared core every family stands on: atomic writes, errors and exit codes, moments,
statistics (no OpenCL), verdicts, run records, the device and its builds."""
