"""ctr_vision: Guide-wire segmentation in side-view microscope images; the segmentation node."""
