"""The 1-D integral estimators and the random walks: one Case type for both (cases.py), the
expression language, truths (quadrature; Nystrom and Neumann series for walks), the kernel
specialised to a case, and the launches that run it."""
