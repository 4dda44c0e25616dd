# Thesis metrics of one joint (eq. 4.23-4.26). Angles in degrees (report units), torques in N m.
string name
float64 xi_max_deg          # max |xi~|            (4.24)
float64 xi_rmse_deg         # RMSE of xi~          (4.23)
float64 q_imp_max_deg       # peak of q_d,imp
float64 q_imp_min_deg
float64 tp_max_nm           # max |tau_p + tau_refl| from region F   (4.26), NaN if not bilateral
float64 tp_rmse_nm          # RMSE of tau_p + tau_refl from region F (4.25), NaN if not bilateral
float64 region_e_start_s    # NaN if not detected
float64 region_f_start_s    # NaN if not detected
uint64 samples
