"""The printed fiducial marker that stands for the target square (docs/spec.md "Geometry and camera").

The marker's outer black border corners are the four target points of ``vs_core.scene.Scene``, in
the target's fixed order: corner 0 top-left, 1 top-right, 2 bottom-right, 3 bottom-left of the
marker as printed (OpenCV's ArUco corner order), which at the goal pose are the image's top-left,
top-right, bottom-right and bottom-left. The marker is ``cells`` x ``cells`` square cells (the data
bits plus one black border cell on each side); the sheet it is printed on adds a white quiet zone
of ``quiet_zone_cells`` cells on each side.

The same definition is printed by the simulator's renderer and looked for by the detector, so
both agree on the dictionary, the id and the corner order.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

DICTIONARIES = {
    name: getattr(cv2.aruco, name)
    for name in (
        "DICT_APRILTAG_36h11", "DICT_APRILTAG_36h10", "DICT_APRILTAG_25h9", "DICT_APRILTAG_16h5",
        "DICT_4X4_50", "DICT_5X5_50", "DICT_6X6_50", "DICT_7X7_50", "DICT_ARUCO_ORIGINAL",
    )
}
"""Predefined OpenCV dictionaries by name (cv2.aruco.getPredefinedDictionary)."""

DEFAULT_DICTIONARY = "DICT_APRILTAG_36h11"
BORDER_BITS = 1
"""Black border width in cells (OpenCV's default ``markerBorderBits``)."""


def dictionary(name: str) -> cv2.aruco.Dictionary:
    """The predefined OpenCV dictionary ``name`` (one of ``DICTIONARIES``)."""
    try:
        return cv2.aruco.getPredefinedDictionary(DICTIONARIES[name])
    except KeyError:
        raise ValueError(f"unknown marker dictionary {name!r}; allowed: {', '.join(DICTIONARIES)}") from None


@dataclass(frozen=True)
class Marker:
    """One marker of a predefined dictionary, printed with a white quiet zone.

    dictionary: a name of ``DICTIONARIES``; marker_id: its id in the dictionary, 0 <= id < size;
    quiet_zone_cells: white margin of the printed sheet around the black border [cells], >= 1.
    """

    dictionary: str = DEFAULT_DICTIONARY
    marker_id: int = 0
    quiet_zone_cells: int = 1

    def __post_init__(self) -> None:
        size = self.aruco_dictionary().bytesList.shape[0]
        if int(self.marker_id) != self.marker_id or not 0 <= self.marker_id < size:
            raise ValueError(f"marker_id must be an integer in [0, {size - 1}] for {self.dictionary}, got {self.marker_id!r}")
        if int(self.quiet_zone_cells) != self.quiet_zone_cells or self.quiet_zone_cells < 1:
            raise ValueError(f"quiet_zone_cells must be an integer >= 1, got {self.quiet_zone_cells!r}")

    def aruco_dictionary(self) -> cv2.aruco.Dictionary:
        return dictionary(self.dictionary)

    @property
    def cells(self) -> int:
        """Cells along one side of the black square: data bits plus the two border cells."""
        return int(self.aruco_dictionary().markerSize) + 2 * BORDER_BITS

    @property
    def sheet_cells(self) -> int:
        """Cells along one side of the printed sheet (marker and quiet zone)."""
        return self.cells + 2 * self.quiet_zone_cells

    def cell_image(self) -> np.ndarray:
        """The marker as printed, one pixel per cell: (cells, cells) uint8, 0 black, 255 white
        (cv2.aruco.generateImageMarker)."""
        return cv2.aruco.generateImageMarker(self.aruco_dictionary(), int(self.marker_id), self.cells, borderBits=BORDER_BITS)

    def sheet_image(self) -> np.ndarray:
        """The printed sheet, one pixel per cell: (sheet_cells, sheet_cells) uint8 with the white quiet zone."""
        q = self.quiet_zone_cells
        return cv2.copyMakeBorder(self.cell_image(), q, q, q, q, cv2.BORDER_CONSTANT, value=255)
