"""The OpenCL C kernels and their headers. Installed, this folder is the package harness.kernels
(setup.py maps it there): the harness finds them through its own package, never a checkout."""
