# Default plant: a two-phase hybrid step motor of the Aerotech 310SMB3 class
# (NEMA 34, 2.6 N m stall, 6 A rated, 80 V), two H-bridges on an 80 V bench
# supply, a 1000 ppr encoder, two Hall current sensors, and the single-link
# load of the paper (21 cm bar with a brass ball at its end).
# The paper gives no motor constants: every value below is physically
# plausible for that class; its provenance is the comment beside it.
# Units are SI; each name ends with its unit.
motor_plant:
  ros__parameters:
    electrical: full_order             # model (1) fed by the bridges (the paper's); ideal_current: the current-fed model of refs. [10], [19]
    # --- motor, model (1) ---------------------------------------------------
    rotor_teeth: 50                    # N_r [-]: 1.8 deg hybrid stepper (200 full steps/rev)
    torque_constant_Nm_A: 0.31         # K_m = N_r i_f L_m1 [N m/A]: 2.6 N m stall = sqrt(2) K_m 6 A, both phases on
    flux_harmonic_ratios: [1.0, 0.0, 0.03, 0.0, 0.01]  # L_mj/L_m1, j = 1..5 (n = 5) [-]: assumed; "much smaller than L_m1"
    cogging_torques_Nm: [0.08, 0.0]    # C_j = N_r i_f^2 j L_fj / 2, j = 4, 5 [N m]: detent at 4 N_r theta, ~3 % of stall (assumed)
    resistance_ohm: 0.4                # R [ohm]: NEMA 34, 5.5 A datasheet class
    inductance_H: 0.0035               # L0 [H]: NEMA 34, 5.5 A datasheet class
    rotor_inertia_kg_m2: 0.00014       # J_rotor [kg m^2]: datasheet class
    viscous_friction_Nm_s_rad: 0.002   # D [N m s/rad]: assumed
    # friction of a bench (off here; config/motor_bench.yaml turns it on)
    coulomb_friction_Nm: 0.0           # T_C [N m]: 0 = none; bench class 0.02 (two ball bearings and a seal, ~1 % of stall)
    stribeck_friction_Nm: 0.0          # T_S [N m]: static friction above T_C; breakaway at T_C + T_S
    stribeck_speed_rad_s: 0.05         # omega_S [rad/s]: T_S exp(-(omega/omega_S)^2)
    stick_band_rad_s: 0.001            # |omega| [rad/s] below which the rotor sticks under breakaway (Karnopp)
    # winding temperature: R(T) = R (1 + alpha dT), C_th dT/dt = R(T) (i_a^2 + i_b^2) - dT / R_th
    resistance_temp_coeff_1_K: 0.0     # alpha [1/K]: 0 = R constant; copper 0.00393
    thermal_resistance_K_W: 1.5        # R_th [K/W]: winding to ambient, NEMA 34 class
    thermal_time_constant_s: 900.0     # tau_th = R_th C_th [s]: NEMA 34 class, 10-20 min
    # --- load: T_L = m g l sin(theta), theta = pi is the link vertical ----------
    # The project's first guess (57 g bar, 120 g ball: J_L = 6.9e-3 kg m^2) makes the
    # paper's gains (k_omega = 5 A s/rad) with the paper's 20 Hz speed filter
    # unstable: the speed loop's pole k_omega K_m / J = 220 rad/s sits beyond the
    # filter's 126 rad/s (measured: unstable below ~27 Hz of filter bandwidth).
    # A steel bar 20 x 5 mm and a 40 mm brass ball, just as plausible for the
    # photo of Fig. 4, give J = 1.78e-2 kg m^2 and m g l = 0.81 N m (31 % of
    # stall), with which the paper's gains and filter are stable, but for Pade
    # m = 7 at 20 Hz, which trips (overcurrent at 4.64 s) on these masses and runs
    # from 1.01x them: the rig the paper's filter implies ("inferred rig" of
    # stepper compare, docs/results.md) is at least 1 % heavier. The masses stay
    # as estimated from the photo; they are not moved towards a table.
    bar_mass_kg: 0.165                 # steel bar 210 x 20 x 5 mm, 7850 kg/m^3 (assumed geometry)
    bar_length_m: 0.21                 # paper, section VI-A
    ball_mass_kg: 0.285                # brass ball, 40 mm diameter, 8500 kg/m^3 (assumed)
    ball_arm_m: 0.23                   # bar length + ball radius
    # --- drive -----------------------------------------------------------------
    bus_voltage_V: 80.0                # paper: TDK-Lambda GEN-300-11 set to 80 V
    supply_current_limit_A: 10.0       # paper: supply current limit 10 A
    pwm_mode: averaged                 # 'averaged' duty cycle, or 'switched' 4 kHz unipolar PWM
    computation_delay_samples: 0       # 1: voltages applied one sample late (DSP register update)
    dead_time_s: 0.0                   # t_d [s] per switching edge: 0 = none; gate-driver class 1-2 us
    dead_time_compensation: false      # the drive adds 2 t_d / Ts sign(i) to each duty cycle
    trip_current_A: 12.0               # phase current trip of the drive [A]: 2x the rated 6 A (assumed; drives of the class trip at 1.5-2.5x)
    trip_speed_rad_s: 60.0             # overspeed trip [rad/s] (~570 rpm): 30x the reference's 1.9 rad/s peak (assumed)
    # --- sensors ---------------------------------------------------------------
    encoder_ppr: 1000                  # paper: 1000 ppr, x4 quadrature decoding = 4000 counts/rev
    encoder_eccentricity_rad: 0.0      # once-per-rev error e sin(theta + phase) [rad]: 0 = none; class 1e-3 (~3 arc-min)
    encoder_eccentricity_phase_rad: 0.0  # its phase [rad]
    encoder_line_error_rad: 0.0        # std of each line's position error [rad], drawn from the seed: 0 = none; class 2e-4
    current_noise_std_A: 0.005         # Hall sensor noise [A] (assumed; 0 for ideal runs)
    current_offset_A: [0.0, 0.0]       # Hall sensor offsets, phases a and b [A]
    current_gain_error: [0.0, 0.0]     # relative gain errors of the Hall channels [-]: 0 = none; class +/-0.01
    current_offset_drift_A: [0.0, 0.0] # offset drift as the sensors warm up [A]: 0 = none; class +/-0.02
    current_offset_drift_time_s: 60.0  # time constant of that drift [s]
    current_adc_bits: 12               # 12-bit ADC of the TMS320F28335 (paper's DSP)
    current_sensor_range_A: 10.0       # +/- full scale of the current channels [A] (assumed)
    seed: 1                            # seed of the sensor noise
    # --- integration and initial state -----------------------------------------
    substeps: 1                        # RK4 steps per Ts: 1 is within 1e-5 of an ADC LSB of 64 steps (tests/test_plant.py::test_convergence)
    initial_theta_rad: 3.141592653589793  # paper: theta(0) = pi, link vertical
    initial_omega_rad_s: 0.0           # paper: at rest
