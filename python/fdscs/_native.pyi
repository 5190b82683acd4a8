"""Type stubs of the compiled module (python/src/lib.rs)."""

import os
from typing import Literal, Optional, Union

import numpy as np
import numpy.typing as npt

__version__: str

class Engine:
    """A stereo engine: the authors' FDSCS model, its buffers and its threads.

    One engine per camera (buffers are kept for the last image size). Engines
    are independent and run concurrently in different threads (the GIL is
    released while the network runs); calls on one engine from several
    threads run one after the other.

    Raises ``WeightsNotFoundError`` (a ``FileNotFoundError``) when no weights
    file is found, ``WeightsError`` for a file that is not the authors'
    weights, ``InvalidInputError`` (a ``ValueError``) for bad options.
    """

    def __init__(
        self,
        weights: Optional[Union[str, os.PathLike[str]]] = None,
        threads: Optional[int] = None,
        precision: Literal["exact", "fast"] = "exact",
        max_pixels: Optional[int] = None,
    ) -> None: ...
    def infer(
        self,
        left: npt.NDArray[np.uint8],
        right: npt.NDArray[np.uint8],
        out: Optional[npt.NDArray[np.float32]] = None,
        lr_check: Optional[float] = None,
        max_disparity: Optional[float] = None,
    ) -> npt.NDArray[np.float32]:
        """Disparity of a rectified pair: two H×W×3 uint8 RGB arrays (any
        strides; C-contiguous ones are read without a copy) in, an H×W float32
        array of left-image pixels out. ``out``, if given, is a C-contiguous
        H×W float32 array written in place and returned (no allocation).
        ``lr_check``, a threshold in pixels, runs the left-right check (a
        second pass on the mirrored, swapped pair): pixels whose two views
        disagree by more than it, or whose match is outside the image, are
        ``inf``. ``max_disparity``, the scene's largest disparity in pixels:
        beyond the network's 256 the pair is downscaled by the smallest
        integer factor that fits and the map scaled back.

        Raises ``InvalidInputError`` (a ``ValueError``) for a wrong dtype or
        shape, mismatched sizes, a side under 32 px or more pixels than
        ``max_pixels``."""
    @property
    def precision(self) -> Literal["exact", "fast"]:
        """The precision that runs ("exact" when "fast" was asked for on a CPU
        without its instructions; ``notice`` then says so)."""
    @property
    def tier(self) -> str:
        """The kernel tier that runs: "fp32", "avx2", "avx-vnni", "avx512-vnni",
        "avx512-bf16" or "amx" (the environment variable ``FDSCS_ISA`` caps it)."""
    @property
    def notice(self) -> Optional[str]:
        """Why the engine runs differently from what was asked, or None."""
    @property
    def threads(self) -> int: ...
    @property
    def max_pixels(self) -> int: ...

def depth(disparity: npt.NDArray[np.float32], focal_px: float, baseline_m: float) -> npt.NDArray[np.float32]:
    """Depth in metres, ``focal_px * baseline_m / d`` where ``d > 0``, else 0
    (the values of ``fdscs run --depth OUT.pfm``). Raises ``InvalidInputError``
    for a non-positive focal length or baseline, or a wrong dtype or shape."""
