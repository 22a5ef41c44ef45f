"""Which packages the wheel holds; everything else about the package is in pyproject.toml.

Every package under harness/ and reports/ is found anew at each build, so a new subpackage needs
no edit here. kernels/ stays at the top of the repository and installs as the package
harness.kernels (its folders as its subpackages), so an installed harness finds its kernels
through itself. This is the one thing pyproject.toml cannot say: its packages.find finds
packages only under their own names' folders."""
from setuptools import find_namespace_packages, setup

setup(packages=find_namespace_packages(include=["harness", "harness.*", "reports", "reports.*"], exclude=["*__pycache__"])
      + ["harness.kernels"] + ["harness.kernels." + p for p in find_namespace_packages("kernels", exclude=["*__pycache__"])],
      package_dir={"harness.kernels": "kernels"})
