"""Stage three: the thigh-only estimator and the Kalman fusion of knee estimates."""
