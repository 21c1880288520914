"""PNG reading and writing through OpenCV, in RGB(A) channel order."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from twin.errors import InputError


def read_png(path: str | Path, error: type[InputError] = InputError) -> np.ndarray:
    """Read a PNG unchanged (8- or 16-bit, 1, 3 or 4 channels), channels as RGB(A)."""
    path = Path(path)
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise error(path, "unreadable image (not a valid PNG)")
    if img.ndim == 3 and img.shape[2] == 3:
        img = cv2.cvtColor(img, cv2.COLOR_BGR2RGB)
    elif img.ndim == 3 and img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2RGBA)
    return img


def write_png(path: str | Path, img: np.ndarray) -> None:
    """Write an (H,W) / (H,W,3) RGB / (H,W,4) RGBA uint8 or uint16 array as PNG."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if img.ndim == 3 and img.shape[2] == 3:
        img = cv2.cvtColor(img, cv2.COLOR_RGB2BGR)
    elif img.ndim == 3 and img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_RGBA2BGRA)
    if not cv2.imwrite(str(path), img):
        raise InputError(path, "could not write PNG")
