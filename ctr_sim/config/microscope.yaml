# Simulated side-view microscope (ctr_sim.render.MicroscopeRenderer). SI units: metres, radians; grey levels 0..255.
# The camera is fixed to the world and looks at the x-y plane of frame O (docs/architecture.md "Robot model").
microscope:
  width: 640                     # [px]
  height: 480                    # [px]
  pixel_size: 20.0e-6            # [m/px]: a 12.8 x 9.6 mm field of view
  origin_px: [80.0, 380.0]       # (u, v) of frame O's origin with the stage at zero (the node shifts it with the stage)
  rotation: 0.0                  # [rad] angle of x_O in the picture, counter-clockwise as seen
  frame_rate: 10.0               # [Hz] seed 000 Sec. 6.1
  seed: 0
  background_level: 210.0        # bright field [grey]
  instrument_level: 30.0         # opaque instrument at contrast 1 [grey]
  tissue_transmission: 0.86
  vessel_transmission: 0.88
  tissue_texture: 0.025          # relative std of the (static) tissue texture
defects:
  noise_std: 2.0                 # [grey levels], new each frame
  blur_sigma_px: 0.7             # defocus [px]
  illumination_gradient: 0.15    # peak-to-peak fraction across the diagonal
  illumination_angle: null       # [rad]; null = drawn from the seed
  vignetting: 0.2                # darkening at the corners (fraction)
  stain_count: 3                 # static lens stains
  stain_radius_px: [6.0, 20.0]
  stain_opacity: [0.1, 0.35]
  contrast: 1.0
