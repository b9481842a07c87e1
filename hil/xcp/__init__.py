"""XCP on CAN with the firmware's slave: pyxcp as the master (:mod:`hil.xcp.master`), the key of the
seed (:mod:`hil.xcp.seedkey`), calibration values and measurements by name (:mod:`hil.xcp.names`),
and a master attached to a SIL run (:mod:`hil.xcp.session`)."""
