"""The vision pipeline: one microscope frame, the stage encoders at its stamp and the controller's mode in, what the
segmenter saw in frame O out.  The vision node runs it on every frame and ctr_sim.closed_loop runs the same object
from the same parameters, so the harness predicts what the suite does.  No ROS here.

Frames: the microscope is fixed to the world (frame W = the stage frame); frame O (the support tube's tip) is W
translated by the stage position, so it moves in the picture when the stage moves.  ``world`` is the calibration of
W (its origin's pixel when the stage reads zero, pixel size, rotation); for each frame, O's pixel is
world.to_pixel(stage_xy), with stage_xy the ENCODER position at the image's stamp, so that tip + stage is the
camera's world measurement of the tip (the carriage's backlash included), which is what the controller needs.

The fit's load (``load_in_vessel``): "any" fits every load direction in every mode; "transverse", once the tip is
through the hole it punctured (ORIENT and ADVANCE), allows no load along the wire (the hole's load is transverse;
GuideWireSegmenter.segment(axial_load=False)) and lets the kinked fit find the hole H.  The hole is fixed in the
tissue, so the last frame's H (kept in frame W) is where the next frame's search for it starts.
"""
from __future__ import annotations

import numpy as np

from ctr_common.inputs import wire_through_hole
from ctr_vision.segment import Calibration, GuideWireSegmenter, SegmentationResult

LOAD_IN_VESSEL = ("any", "transverse")


class VisionPipeline:
    """``process(image, stage_xy, mode)`` for each frame in turn.  world: Calibration of frame W; wire_diameter,
    stent_diameter [m] (robot.yaml); load_in_vessel: LOAD_IN_VESSEL (ValueError otherwise)."""

    def __init__(self, world: Calibration, wire_diameter: float = 70e-6, stent_diameter: float = 0.2e-3,
                 load_in_vessel: str = "any"):
        if load_in_vessel not in LOAD_IN_VESSEL:
            raise ValueError(f"parameter load_in_vessel must be one of {LOAD_IN_VESSEL}, got {load_in_vessel!r}")
        if not isinstance(world, Calibration):
            raise ValueError("world must be a ctr_vision.segment.Calibration")
        GuideWireSegmenter(world, wire_diameter, stent_diameter)  # validates the diameters
        self.world, self.load_in_vessel = world, load_in_vessel
        self.wire_diameter, self.stent_diameter = float(wire_diameter), float(stent_diameter)
        self.hole_w = None   # the last frame's hole H, frame W [m]

    def calibration_at(self, stage_xy) -> Calibration:
        """The calibration of frame O with the stage at stage_xy [m] (frame W)."""
        origin = self.world.to_pixel(np.asarray(stage_xy, float))
        return Calibration(self.world.pixel_size, (float(origin[0]), float(origin[1])), self.world.rotation)

    def axial_load(self, mode) -> bool:
        """Whether the fit allows a load along the wire in ``mode`` (the controller's, int or None)."""
        return self.load_in_vessel == "any" or not wire_through_hole(mode)

    def process(self, image: np.ndarray, stage_xy, mode=None) -> SegmentationResult:
        """Segment one mono8 frame (H, W) with the stage encoders at stage_xy [m] (frame W) at its stamp and the
        controller's mode; the result is in frame O.  ValueError for a malformed image (the segmenter's)."""
        stage_xy = np.asarray(stage_xy, float)
        axial = self.axial_load(mode)
        hint = None if axial or self.hole_w is None else self.hole_w - stage_xy
        res = GuideWireSegmenter(self.calibration_at(stage_xy), self.wire_diameter, self.stent_diameter).segment(
            image, axial_load=axial, hole_hint=hint)
        self.hole_w = None if not res.valid or res.hole is None else res.hole + stage_xy
        return res
