"""Aligning the clocks of recordings made apart: a file's clock against a reference's
(:mod:`.clock`), from sync taps (:mod:`.taps`) or from the angular rates' correlation
(:mod:`.motion`)."""
