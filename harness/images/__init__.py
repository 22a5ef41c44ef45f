"""Images: their statistics (stats.py: per-pixel moments, blocks, z and Welch tests), their files
(io.py: EXR out, tone-mapped PNG, data URIs), and the `images` command that compares two renders
from any renderer (inputs.py reads them, compare.py tests them, colour_diff.py measures CIEDE2000).
Nothing here imports OpenCL."""
