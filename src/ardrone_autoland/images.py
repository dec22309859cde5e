"""The one image type: a numpy uint8 array in OpenCV's layout (H x W x 3 BGR, or H x W)."""

from __future__ import annotations

from typing import TypeAlias

import numpy as np
from numpy.typing import NDArray

Image: TypeAlias = NDArray[np.uint8]
