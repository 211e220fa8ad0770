# The default plant of config/motor.yaml with what a real bench adds, every effect on at
# a datasheet-class value (never tuned to a figure of the paper): H-bridge dead-time,
# Coulomb and Stribeck friction with stick, encoder eccentricity and line errors,
# Hall gain errors and offset drift, and a winding resistance that follows its
# temperature. `stepper compare` runs each alone and all together ("what a bench
# adds"); the robustness and envelope studies take this file with --motor.
motor_plant:
  ros__parameters:
    electrical: full_order
    rotor_teeth: 50
    torque_constant_Nm_A: 0.31
    flux_harmonic_ratios: [1.0, 0.0, 0.03, 0.0, 0.01]
    cogging_torques_Nm: [0.08, 0.0]
    resistance_ohm: 0.4
    inductance_H: 0.0035
    rotor_inertia_kg_m2: 0.00014
    viscous_friction_Nm_s_rad: 0.002
    coulomb_friction_Nm: 0.02          # two ball bearings and a shaft seal, NEMA 34 class: ~1 % of the 2.6 N m stall
    stribeck_friction_Nm: 0.01         # breakaway 0.03 N m, 1.5x Coulomb (typical static/kinetic ratio of greased bearings)
    stribeck_speed_rad_s: 0.05         # Stribeck speed of rolling bearings, 0.01-0.1 rad/s class
    stick_band_rad_s: 0.001
    resistance_temp_coeff_1_K: 0.00393 # copper
    thermal_resistance_K_W: 1.5        # winding to ambient, NEMA 34 class
    thermal_time_constant_s: 900.0     # NEMA 34 class, 10-20 min
    bar_mass_kg: 0.165
    bar_length_m: 0.21
    ball_mass_kg: 0.285
    ball_arm_m: 0.23
    bus_voltage_V: 80.0
    supply_current_limit_A: 10.0
    pwm_mode: averaged
    computation_delay_samples: 0
    dead_time_s: 1.5e-6                # MOSFET gate drivers for 80-100 V bridges, datasheet class 1-2 us
    dead_time_compensation: false      # as the paper's DSP code is not known to compensate
    trip_current_A: 12.0
    trip_speed_rad_s: 60.0
    encoder_ppr: 1000
    encoder_eccentricity_rad: 0.001    # modular 1000 ppr encoder, accuracy class +/-3 arc-min
    encoder_eccentricity_phase_rad: 0.0
    encoder_line_error_rad: 0.0002     # 3 % of a line pitch (6.3 mrad), seeded
    current_noise_std_A: 0.005
    current_offset_A: [0.0, 0.0]
    current_gain_error: [0.01, -0.01]  # Hall current sensors, +/-1 % gain error class
    current_offset_drift_A: [0.02, -0.02]  # Hall offset thermal drift class, reached as they warm up
    current_offset_drift_time_s: 60.0
    current_adc_bits: 12
    current_sensor_range_A: 10.0
    seed: 1
    substeps: 1
    initial_theta_rad: 3.141592653589793
    initial_omega_rad_s: 0.0
