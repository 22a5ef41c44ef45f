"""Light transport: scenes (TOML), their truths, kernels specialised to each scene's
features, renders and the statistics on images."""
