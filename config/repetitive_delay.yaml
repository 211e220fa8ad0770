# Delay-line (infinite-memory) repetitive learning control, (12)-(13).
# Common gains of section VI. ROS 2 parameter-file form: one section per controller node.
speed_filter:
  ros__parameters:
    model: constant_acceleration       # 3-state steady-state Kalman filter of ref. [21]
    bandwidth_hz: 80.0                 # cut-off = Butterworth pole radius [Hz]: the widest stable load range (stepper robustness --filter-map); paper 20 Hz
    encoder_ppr: 1000                  # quantum 2 pi / 4000 rad; R = quantum^2 / 12

position_controller:
  ros__parameters:
    algorithm: repetitive_delay
    rotor_teeth: 50                    # N_r [-] (known, section II)
    inductance_H: 0.0035               # L0 [H] (known, section II)
    period_s: 4.0                      # T* [s]
    reference_amplitude_rad: 1.2       # input of filter (20): 1.2 sin(pi t / 2)
    reference_pole_rad_s: 12.0         # (s + 12)^3 of filter (20)
    reference_offset_rad: 3.141592653589793  # theta*(0) = pi = theta(0)
    k_theta: 13.0                      # [1/s], section VI
    k_omega: 5.0                       # [A s/rad], section VI
    k_v: -2.0                          # [A/rad], section VI
    mu_q: 3.0                          # (chosen: the paper gives none for this scheme; 3 learns within 3 trials, peak current 4.1 A)
    bound_q: 5.0                       # B_q [A] (chosen, as the adaptive set)
    delta_s: 0.5                       # delta_s [A] of sat_B (chosen: 10 % of B_q)
    r_q: 0.0035                        # r_q = L0 [H] in F_q (12)
    sign_b_c: -1                       # sgn(b_c), b_c = k_omega L0 - R J/K_m = 0.0175 - 0.4*0.0178/0.31 < 0 (nominal datasheet data)
    q_filter_half_width: 80            # 161-sample (40 ms) centred average of the stored period (chosen: the paper's unfiltered scheme, 0, re-learns sample-rate noise and diverges after ~5 trials here; 20 still does, 80 is stable over 36 s)

current_controller:
  ros__parameters:
    algorithm: repetitive_delay
    rotor_teeth: 50                    # N_r [-]
    inductance_H: 0.0035               # L0 [H]
    period_s: 4.0                      # T* [s]
    k_id: 9.0                          # section VI
    k_iq: 9.0                          # section VI
    r_d: 0.0035                        # r_d = L0 [H], section VI
    r_q: 0.0035                        # r_q = L0 [H], section VI
    mu_alpha: 3.0                      # (chosen, half of the Padé set's 6)
    mu_delta: 3.0                      # (chosen)
    bound_qd: 10.0                     # B_qd [V] (chosen, as the adaptive set)
    bound_qq: 10.0                     # B_qq [V] (chosen)
    delta_s: 1.0                       # delta_s [V] of sat_B (chosen: 10 % of the bounds)
    q_filter_half_width: 80            # 161-sample (40 ms) centred average of the stored period (as the position loop)
