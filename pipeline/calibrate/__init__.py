"""``armtrack calibrate``: the sensors' errors fitted (:mod:`.run`: fit and apply) and the gyro's
noise (:mod:`.allan`: the Allan deviation)."""
