"""fdscs: fast deep stereo on the CPU.

A rectified left/right pair in, a dense disparity map out, from the authors'
trained FDSCS network (Yee & Chakrabarti, WACV 2020)::

    import fdscs
    eng = fdscs.Engine()                  # weights: $FDSCS_WEIGHTS, then the default location
    disp = eng.infer(left, right)         # H×W×3 uint8 in, H×W float32 (pixels) out
    z = fdscs.depth(disp, focal_px=721.5, baseline_m=0.54)

Outputs this version has: disparity (and depth from it). The engine releases
the GIL while it runs: engines in different threads run at once.
"""

from .errors import Error, InvalidInputError, WeightsError, WeightsNotFoundError
from ._native import Engine, __version__, depth

__all__ = [
    "Engine",
    "depth",
    "Error",
    "InvalidInputError",
    "WeightsError",
    "WeightsNotFoundError",
    "__version__",
]
