"""The live link to the boats: MAVLink to ArduPilot Rover boats (``aslap fly``) and
simulated boats to rehearse with (``aslap boats``)."""
