# A NEMA 17 class motor (the worked example of docs/howto/your-motor.md), from the
# datasheet values a user reads for a 17HS19-2004S1 class motor: 1.8 deg, holding torque
# 0.59 N m at the rated 2.0 A (both phases on), 1.4 ohm and 3.0 mH per phase, rotor
# inertia 82 g cm^2; a 24 V, 3 A supply; and a light single link (an aluminium bar with
# a steel ball), since the paper's link weighs more than this motor holds.
# Values not on such a datasheet are assumed at the class's size; the comment says so.
# Units are SI; each name ends with its unit.
motor_plant:
  ros__parameters:
    electrical: full_order             # model (1) fed by the bridges; ideal_current: the current-fed model of refs. [10], [19]
    # --- motor, model (1) ---------------------------------------------------
    rotor_teeth: 50                    # N_r [-]: 1.8 deg hybrid stepper (200 full steps/rev)
    torque_constant_Nm_A: 0.209        # K_m [N m/A]: T_hold / (sqrt(2) I_rated) = 0.59 / (sqrt(2) 2.0), both phases on
    flux_harmonic_ratios: [1.0, 0.0, 0.03, 0.0, 0.01]  # L_mj/L_m1, j = 1..5 (n = 5) [-]: assumed; "much smaller than L_m1"
    cogging_torques_Nm: [0.018, 0.0]   # C_j, j = 4, 5 [N m]: detent ~3 % of holding (datasheet class 1.5-2.5 N cm; assumed)
    resistance_ohm: 1.4                # R [ohm]: datasheet, per phase
    inductance_H: 0.003                # L0 [H]: datasheet, per phase
    rotor_inertia_kg_m2: 8.2e-06       # J_rotor [kg m^2]: datasheet 82 g cm^2
    viscous_friction_Nm_s_rad: 0.0001  # D [N m s/rad]: assumed, NEMA 17 class (1/20 of the NEMA 34's)
    # friction of a bench (off here; config/motor_bench.yaml turns it on)
    coulomb_friction_Nm: 0.0           # T_C [N m]: 0 = none; bench class 0.02 (two ball bearings and a seal, ~1 % of stall)
    stribeck_friction_Nm: 0.0          # T_S [N m]: static friction above T_C; breakaway at T_C + T_S
    stribeck_speed_rad_s: 0.05         # omega_S [rad/s]: T_S exp(-(omega/omega_S)^2)
    stick_band_rad_s: 0.001            # |omega| [rad/s] below which the rotor sticks under breakaway (Karnopp)
    # winding temperature: R(T) = R (1 + alpha dT), C_th dT/dt = R(T) (i_a^2 + i_b^2) - dT / R_th
    resistance_temp_coeff_1_K: 0.0     # alpha [1/K]: 0 = R constant; copper 0.00393
    thermal_resistance_K_W: 3.0        # R_th [K/W]: winding to ambient, NEMA 17 class (assumed)
    thermal_time_constant_s: 600.0     # tau_th [s]: NEMA 17 class, ~10 min (assumed)
    # --- load: T_L = m g l sin(theta), theta = pi is the link vertical ----------
    bar_mass_kg: 0.0122                # aluminium bar 150 x 10 x 3 mm, 2700 kg/m^3
    bar_length_m: 0.15                 # the bar's length
    ball_mass_kg: 0.0329               # steel ball, 20 mm diameter, 7850 kg/m^3
    ball_arm_m: 0.16                   # bar length + ball radius
    # --- drive -----------------------------------------------------------------
    bus_voltage_V: 24.0                # a 24 V supply, the usual bus of NEMA 17 drives
    supply_current_limit_A: 3.0        # the supply's 3 A limit
    pwm_mode: averaged                 # 'averaged' duty cycle, or 'switched' 4 kHz unipolar PWM
    computation_delay_samples: 0       # 1: voltages applied one sample late (DSP register update)
    dead_time_s: 0.0                   # t_d [s] per switching edge: 0 = none; gate-driver class 1-2 us
    dead_time_compensation: false      # the drive adds 2 t_d / Ts sign(i) to each duty cycle
    trip_current_A: 4.0                # phase current trip [A]: 2x the rated 2.0 A (assumed, as for the default)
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
    current_sensor_range_A: 5.0        # +/- full scale of the current channels [A]: 2.5x rated (assumed)
    seed: 1                            # seed of the sensor noise
    # --- integration and initial state -----------------------------------------
    substeps: 1                        # RK4 steps per Ts: 1 is within 1e-5 of an ADC LSB of 64 steps (tests/test_plant.py::test_convergence)
    initial_theta_rad: 3.141592653589793  # paper: theta(0) = pi, link vertical
    initial_omega_rad_s: 0.0           # paper: at rest
