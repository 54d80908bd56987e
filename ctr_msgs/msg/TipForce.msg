# The tip-force estimate with its quality (docs/architecture.md). SI units: newtons, metres.
std_msgs/Header header
bool valid
geometry_msgs/Vector3 force   # [N], frame O
float64 magnitude             # |F| = P*sqrt(1+n_F^2) [N] (what seed 000 Table 2 calls the force magnitude)
float64 vertical              # P of seed 000 eq. A9 [N]
float64 direction             # n_F: F = P*(-n_F, 1) in the wire's clamp frame at A (Howell's sign, docs/seeds.md)
float64[4] covariance         # 2x2 row-major covariance of (force.x, force.y) [N^2]; large along the wire,
                              # whose axial load the shape barely shows.  With valid false and a "no contact"
                              # reason (a known zero force): the variance of the normal load that was found
                              # within contact_sigma std of zero, along the wire's normal at its end; else zeros
float64 residual              # RMS misfit between observed and modelled centreline [m]
string reason                 # why the estimate is invalid, or which model produced a valid one:
                              # "whole wire" (seed 000's tip-loaded cantilever A..B), "through hole" (the
                              # cantilever A..H loaded at the hole, the wire straight beyond it), "free clamp"
                              # (the exit angle fitted too)
