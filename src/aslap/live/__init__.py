"""The live link to the boats: ``aslap fly`` commanding ArduPilot Rover boats over
MAVLink. Its own layer above :mod:`aslap.field` (it flies a field session); the
rehearsal boats (:mod:`aslap.rehearsal`) sit above it."""
