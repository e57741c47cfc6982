"""The image a frame carries (schema field `image`: {encoding: "png", width, height, data}): an
(H, W, 3) uint8 RGB picture as lossless PNG and back. Part of the wire contract, so a driver
(robots/sapien_sim/world.py writes it) and perception (services/perception/detect.py reads it)
share it without importing each other. OpenCV is imported only by the trials that send images.
"""
from __future__ import annotations

import numpy as np

from protocol.errors import GazelabError


class ImageError(GazelabError, ValueError):
    """An image frame that cannot be decoded."""


def decode(image: dict) -> np.ndarray:
    """(H, W, 3) uint8 RGB from a frame's `image` {encoding: "png", width, height, data}."""
    import cv2
    if image.get("encoding") != "png":
        raise ImageError(f"image encoding {image.get('encoding')!r} not supported (png only)")
    bgr = cv2.imdecode(np.frombuffer(image["data"], dtype=np.uint8), cv2.IMREAD_COLOR)
    if bgr is None:
        raise ImageError("image data is not a PNG OpenCV can decode")
    if bgr.shape[:2] != (image["height"], image["width"]):
        raise ImageError(f"image is {bgr.shape[1]}x{bgr.shape[0]}, the frame says {image['width']}x{image['height']}")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def encode(rgb: np.ndarray) -> dict:
    """A frame's `image` field for an (H, W, 3) uint8 RGB picture: lossless PNG."""
    import cv2
    ok, buf = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 1])
    if not ok:
        raise ImageError("OpenCV could not encode the picture as PNG")
    return {"encoding": "png", "width": int(rgb.shape[1]), "height": int(rgb.shape[0]), "data": buf.tobytes()}
