"""The transport kernel's names where they were before the module was split (encode.py: the
scene's records; source.py: TransportSpec and the kernel's source; launch.py: renders), for
importers not yet moved; remove it once nothing imports it."""
from .abi import DEFECTS, LANES, METHOD_CODE, MIS_CODE, PIXEL_WORDS, PRIM_WORDS  # noqa: F401
from .encode import medium_arrays, ordered_primitives, scene_arrays, scene_buffer, spectra  # noqa: F401
from .launch import (BATCHES, LOCAL_SIZE, PATHS_PER_LAUNCH, SPLAT_CHUNK, RenderSums, _splat,  # noqa: F401
                     render_splats, render_sums, strategies_of, strategy_images)
from .source import (FEATURES, SPLATTING, TransportSpec, compiled_features, kernel_spec,  # noqa: F401
                     spectral_lines, wavelength_sampling)
