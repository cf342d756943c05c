"""The lines ``aslap boats`` prints for the boats' events."""

from __future__ import annotations


def describe(entry: dict) -> str | None:
    """The line ``aslap boats`` prints for a log entry, or None (a message received, a
    reading, a report of what went out, a target sent again unchanged)."""
    e, kind = entry, entry.get("event")
    if kind in (None, "reading", "report") or (kind == "target" and e.get("repeat")):
        return None
    if kind == "mode":
        reasons = {"switch": "crew switch", "command": "commanded", "crew": "crew go-to"}
        reasons |= {"mission-end": "MIS_DONE_BEHAVE", "ekf-failsafe": "EKF failsafe"}
        reasons |= {"fence": "fence breach"}
        text = f"mode {e['mode']} ({reasons.get(e['reason'], e['reason'])})"
    elif kind == "mode-refused":
        text = f"mode {e['mode']} refused"
    elif kind == "target":
        text = f"target accepted {e['lat']:.7f},{e['lon']:.7f}"
    elif kind == "reached":
        text = f"reached ({e['mode']}, seq {e['seq']}) at {e['lat']:.7f},{e['lon']:.7f}"
    elif kind == "fence":
        text = f"fence accepted: {len(e['polygons'])} polygon(s), {len(e['circles'])} circle(s)"
    elif kind == "fence-refused":
        text = f"fence of {e['items']} item(s) refused ({e['result']})"
    elif kind in ("fence-enabled", "fence-disabled"):
        text = f"{kind}: {', '.join(e.get('types', [])) or 'no type'} on"
    elif kind == "fence-breach":
        text = (
            f"fence breached ({', '.join(e['types'])}, {e['distance']:g} m out): "
            f"FENCE_ACTION {e['action']}, now {e['mode']}"
        )
    elif kind == "refused":
        text = f"refused a packet from {e['src'][0]}/{e['src'][1]} ({e['reason']}); more unlogged"
    elif kind == "disarmed" and e.get("reason") == "fence":
        text = "disarmed (fence breach)"
    elif kind == "mission":
        text = f"mission of {e['items']} item(s) accepted"
    elif kind == "mission-clear-refused":
        text = f"mission clear refused while running ({e['items']} item(s) kept)"
    elif kind == "mission-complete":
        text = f"mission complete (seq {e['seq']})"
    elif kind == "mission-current":
        text = f"mission current {e['seq']}{' (reset, resumed)' if e['reset'] else ''}"
    elif kind == "mission-restarted":
        text = f"mission changed: seq {e['seq']} restarted"
    elif kind == "crew-target":
        text = f"crew go-to {e['lat']:.7f},{e['lon']:.7f} (GCS 255)"
    elif kind in ("gps-lost", "gps-fix", "ekf-failsafe", "ekf-failsafe-cleared"):
        text = {"gps-lost": "GPS fix lost", "gps-fix": "GPS fix", "ekf-failsafe": "EKF failsafe",
                "ekf-failsafe-cleared": "EKF failsafe cleared"}[kind]  # fmt: skip
    elif kind == "latent-reading":
        text = f"latent reading {e['value']:.6g} at {e['lat']:.7f},{e['lon']:.7f}"
    elif kind in ("sensor-stop", "sensor-resume"):
        text = "sensor stopped" if kind == "sensor-stop" else "sensor back"
    else:
        text = kind
    return f"boats: {e['sim_time']:9.2f} s robot {e['robot']}: {text}"
