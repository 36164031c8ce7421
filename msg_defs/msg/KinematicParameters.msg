# One set of the 21 kinematic error parameters of the machine (see docs/model.md).
# SI units (REP 103): lengths in metres, the revolute-axis angles a1-a3 in radians.

std_msgs/Header header
string id                        # unique id of this parameter set
string source                    # provenance: "nominal", a file path, a calibration run id, ...
builtin_interfaces/Time created  # when the set was made

string[] names                   # the 21 names, docs/model.md order (d1x ... zf)
float64[] values                 # [m | rad] one per name: m for lengths, rad for a1-a3
float64[] std_devs               # [m | rad] standard deviation per name, same units; empty = unknown

# Calibration summary (zero / empty when the set does not come from a calibration)
float64 rms_residual             # [m] RMS of the fit residuals
float64 predicted_max_error      # [m] predicted worst focus error over the workspace
uint32 record_count              # measurement records used by the fit
string summary_json              # further figures as a JSON object (SI units)

# Hand-off signature
string nonce                     # single-use value bound into the signature
string signature                 # hex HMAC-SHA256 over the set and nonce; empty = unsigned
