# Tracking (and in region F telepresence) error of one joint over one region of the
# reference motion (Tables 5.1/5.6/5.11; telerehab_eval/regions.py). Degrees, N m.
string joint
string region                # A, B, C, D (by time), E (from bilateral_start), F (detected)
float64 start_s
float64 end_s                # NaN: to the end of the run
float64 xi_max_deg           # max |xi~| in the region (4.24); NaN: no sample yet
float64 xi_rmse_deg          # RMSE of xi~ in the region (4.23); NaN: no sample yet
float64 tp_max_nm            # region F only (4.26); NaN elsewhere
float64 tp_rmse_nm           # region F only (4.25); NaN elsewhere
uint64 samples
