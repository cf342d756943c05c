"""Rehearsal boats (``aslap boats``): simulated ArduPilot Rover boats that follow
ArduPilot's source, file by file, so that ``aslap fly`` fails against them where it
would fail against a real Rover. Above :mod:`aslap.live`, whose MAVLink they speak."""
