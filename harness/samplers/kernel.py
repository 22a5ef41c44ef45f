"""A sampler case's program: its source inside kernels/samplers.cl, one work-item per
PER_ITEM samples, each sample on its own Philox counter."""
from __future__ import annotations

from ..core.device import KernelSpec
from .cases import SamplerCase
from .grids import COL_BINS, ROW_SHIFT

PER_ITEM = 4096                  # samples per work-item
# the kernel's counters (uint words, in this order) and per-work-item sums (doubles)
STATS = ("failed", "non_finite", "outside", "pdf_bad", "mismatch", "first_bad", "first_mismatch", "max_rel",
         "weight_mismatch", "first_weight", "max_weight_rel")
SUMS = ("w", "ww", "x", "y", "z", "xx", "xy", "xz", "yy", "yz", "zz")
DENSITY_TOL = {"float": "1e-3", "double": "1e-9"}    # |density − pdf| / max, beyond rounding
GROSS_TOL = {"float": "1e-2", "double": "1e-7"}      # beyond any rounding of a float direction
# Where a pdf is steep (a peaked lobe's flank), a float direction pins it only to a few 10⁻³:
# the density check allows differences beyond DENSITY_TOL in this fraction of samples, none
# beyond GROSS_TOL
MISMATCH_FRACTION = 1e-5
DOMAIN_TOL = {"float": "1e-4", "double": "1e-10"}    # | |w| − 1 | on the sphere

_TYPES = {"float": "#define REAL2 float2\n#define REAL3 float3\n",
          "double": "#define REAL2 double2\n#define REAL3 double3\n"}


def spec_for(case: SamplerCase) -> KernelSpec:
    # #line makes the compiler's messages point into the user's own file
    source = ('#include "rng.h"\n#include "mathf.h"\n' + _TYPES[case.precision]
              + f'#line 1 "{case.source_name}"\n{case.source}\n#include "samplers.cl"\n')
    d = {"LANES": "1", "REAL_IS_DOUBLE": "1" if case.precision == "double" else "0",
         "DOMAIN_SPHERE": "1" if case.domain == "sphere" else "0", "HAS_EVAL": "1" if case.has_eval else "0",
         "PER_ITEM": str(PER_ITEM), "DENSITY_TOL": DENSITY_TOL[case.precision],
         "DOMAIN_TOL": DOMAIN_TOL[case.precision]}
    d.update({f"S_{name.upper()}": str(i) for i, name in enumerate(STATS)})
    d.update({"S_WORDS": str(len(STATS)), "SUMS": str(len(SUMS)), "ROW_SHIFT": str(ROW_SHIFT), "COL_BINS": str(COL_BINS)})
    d.update(case.defines)
    return KernelSpec(source, tuple(d.items()), entry="histogram", words=0)
