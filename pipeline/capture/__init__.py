"""``armtrack capture`` and its test bench: a device read into MCAP (:mod:`.run`) and a device
emulated on a pty (:mod:`.emulate`)."""
