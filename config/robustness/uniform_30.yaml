# Plant variants for `stepper robustness --variants config/robustness/uniform_30.yaml`.
#
# Each label draws one relative change x per plant and scales every parameter it
# names by 1 + x (so the two load masses move together, J and m g l with them).
#   uniform: [low, high]   x uniform in [low, high)
#   normal:  [mean, std]   x normal, clipped to mean +/- 3 std
# The factor 1 + x must stay above 0 over the whole range.
samples: 64          # plants drawn, besides the nominal one
seed: 2026           # numpy default_rng seed: the same file gives the same plants
vary:
  R:
    parameters: [resistance_ohm]
    uniform: [-0.3, 0.3]
  K_m:
    parameters: [torque_constant_Nm_A]
    uniform: [-0.3, 0.3]
  load masses:
    parameters: [bar_mass_kg, ball_mass_kg]
    uniform: [-0.3, 0.3]
  D:
    parameters: [viscous_friction_Nm_s_rad]
    uniform: [-0.3, 0.3]
  cogging:
    parameters: [cogging_torques_Nm]
    uniform: [-0.3, 0.3]
