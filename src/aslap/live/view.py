"""The terminal view of ``aslap fly``: one row per boat, redrawn in place, with the
latest events below it. On a non-terminal :class:`Lines` prints each event as a line."""

from __future__ import annotations

import sys
from collections import deque

from aslap.gis import units_of

HEADER = ("robot", "link", "mode", "position", "readings", "last value", "target", "dist", "dec.")


class Table:
    """Redraw the fleet's table on ``stream`` (a terminal), keeping the last events."""

    def __init__(self, stream=None, events: int = 8):
        self.stream = stream or sys.stdout
        self.events: deque[str] = deque(maxlen=events)

    def say(self, line: str) -> None:
        self.events.append(line)

    def __call__(self, flight) -> None:
        budgets = flight.session.budget_status()
        rows = [HEADER if budgets is None else (*HEADER, "budget left", "home")]
        for c in flight.contacts:
            link = "lost" if c.lost else ("ok" if c.heard is not None else "—")
            mode = c.mode_name + ("" if c.armed else " (disarmed)")
            fix = c.track.latest
            pos = f"{fix[1]:.6f}, {fix[2]:.6f}" if fix else "—"
            unit = units_of(flight.session.robot_sensor(c.robot))
            last = f"{c.last_value:.4g} {unit}" if c.last_value is not None else "—"
            if flight.holds.holding(c):
                target, dist = "held for a latent sample", ""
            elif c.target is not None:
                target = f"{c.target[0]:.6f}, {c.target[1]:.6f}"
                d = c.distance()
                dist = f"{d:.1f} m" if d is not None else "—"
            else:
                target, dist = ("waiting" if c.commanding else "—"), ""
            rows.append(
                (
                    str(c.robot),
                    link,
                    mode,
                    pos,
                    str(c.readings),
                    last,
                    target,
                    dist,
                    str(c.decisions),
                )
                + (() if budgets is None else _budget_cells(budgets[c.robot]))
            )
        widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
        lines = ["  ".join(v.ljust(w) for v, w in zip(r, widths, strict=True)) for r in rows]
        lines.insert(1, "  ".join("-" * w for w in widths))
        lines += ["", f"step {flight.session.steps}, {flight.session.n_readings} readings kept"]
        lines += list(self.events)
        self.stream.write("\x1b[H\x1b[J" + "\n".join(lines) + "\n")
        self.stream.flush()


def _budget_cells(b: dict) -> tuple[str, str]:
    """A boat's budget left and its way home, for the table (with its state)."""
    if b["budget_m"] is None:
        return "—", f"{b['home_m']:.0f} m"
    state = (
        " (home for good)" if b["home_for_good"] else " (heading home)" if b["heading_home"] else ""
    )
    return f"{b['budget_left_m']:.0f} of {b['budget_m']:.0f} m", f"{b['home_m']:.0f} m{state}"
