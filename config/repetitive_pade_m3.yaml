# Padé repetitive learning control, m = 3 (paper section VI-C, Table III).
# Common gains of section VI. ROS 2 parameter-file form: one section per controller node.
speed_filter:
  ros__parameters:
    model: constant_acceleration       # 3-state steady-state Kalman filter of ref. [21]
    bandwidth_hz: 80.0                 # cut-off = Butterworth pole radius [Hz]: the widest stable load range (stepper robustness --filter-map); paper 20 Hz
    encoder_ppr: 1000                  # quantum 2 pi / 4000 rad; R = quantum^2 / 12

position_controller:
  ros__parameters:
    algorithm: repetitive_pade
    rotor_teeth: 50                    # N_r [-] (known, section II)
    inductance_H: 0.0035               # L0 [H] (known, section II)
    period_s: 4.0                      # T* [s]
    reference_amplitude_rad: 1.2       # input of filter (20): 1.2 sin(pi t / 2)
    reference_pole_rad_s: 12.0         # (s + 12)^3 of filter (20)
    reference_offset_rad: 3.141592653589793  # theta*(0) = pi = theta(0)
    k_theta: 13.0                      # [1/s], section VI
    k_omega: 5.0                       # [A s/rad], section VI
    k_v: -2.0                          # [A/rad], section VI
    pade_order: 3                      # m, section VI-C
    beta: 0.9                          # beta < 1 (chosen: q_pi Hurwitz, peak gain 1/(1-beta) = 10 at the harmonics)
    #   chosen before any run as a round margin, not fitted: 0.8-0.99 measured in docs/results.md (beta of the Pade sets)
    mu_q: 14.0                         # section VI-C
    r_q: 0.0035                        # r_q = L0 [H] in F_q (12)
    sign_b_c: -1                       # sgn(b_c), b_c = k_omega L0 - R J/K_m = 0.0175 - 0.4*0.0178/0.31 < 0 (nominal datasheet data)

current_controller:
  ros__parameters:
    algorithm: repetitive_pade
    rotor_teeth: 50                    # N_r [-]
    inductance_H: 0.0035               # L0 [H]
    period_s: 4.0                      # T* [s]
    k_id: 9.0                          # section VI
    k_iq: 9.0                          # section VI
    r_d: 0.0035                        # r_d = L0 [H], section VI
    r_q: 0.0035                        # r_q = L0 [H], section VI
    pade_order: 3                      # m, as the position loop
    beta: 0.9                          # as the position loop
    mu_alpha: 6.0                      # section VI-C
    mu_delta: 6.0                      # section VI-C
