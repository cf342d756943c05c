"""How well the planners' cheap rule for ``--goal max`` stands in for the rule it replaces:
the expected fall of the entropy of where the maximum is.

    python scripts/extreme_rule_check.py [--trials 10] [--seed 0] [--steps 5,20,40,60]
                                         [--draws 8192] [--direct-draws 0] [--out FILE.md]

Missions on Lac Hertel (two robots, one per sensor, h_s on) with the info-gain planner
planning for ``max``. Before the team's move at each of ``--steps``, one robot (robot
step-index mod N, so both sensors are checked) has its 8 neighbour moves scored by

* the cheap rule: ``InfoGainPlanner(goal=Goal("max")).scores``, the expected fall of the
  misclassified mass of the level set at the mean's current maximum
  (:mod:`aslap.planning.goals`);
* the entropy rule: the expected fall of H, the entropy (nats) of the argmax's
  distribution over the cells under joint draws of φ (:mod:`aslap.belief.extreme`),
  that a reading there brings. That expected fall is the mutual information I(X*; r) of
  the argmax X* and the reading r, estimated two ways from the same kind of draws:

  - ``bound`` (the reference): I(X*; r) = H(r) − E H(r | X*) ≥ ½ log det Σ_r − ½ log
    det W, exact for H(r) (the reading is Gaussian under the belief) and a Gaussian's
    maximal entropy for the rest, W = E Cov(r | X*) (:func:`bound_falls`: from the
    draws' site values grouped by their argmax cell, the reading's noise taken exactly).
    One set of ``--draws`` draws scores every move; no fantasy is needed (the symmetric
    form predictive entropy search uses; Hernández-Lobato et al., NIPS 2014).
  - ``direct`` (``--direct-draws`` > 0): H(now) − E_r[H(after r)], the fantasised
    reading r by Gauss–Hermite (``NODES`` nodes per field it concerns) and the draws
    after it the draws before it conditioned pathwise (Matheron's rule; Wilson et al.,
    ICML 2020): f' = f + C (ι − ι_d)/(S + R) for a reading of innovation ι, (f, ι_d)
    drawn jointly, so every move and fantasy reuses the same draws and the same noise
    through g (common random numbers). H by counting the draws' argmax cells.

  Both take the belief's own model of a reading: its sensor's field at its cell and,
  with h_s, a pseudo-reading of each other field (noise as at the expected reading, as
  the planners' fantasies take it), each field's innovation independent of the others.

Each entropy estimate is made twice from independent draws. Replicate A is the
reference, and its own Monte Carlo noise caps how well any rule can agree with it;
replicate B, the same rule from other draws, shows that cap: a rule as good as the
entropy rule itself scores about B's numbers against A.

Printed (a markdown table; ``--out`` writes it too): how often each rule's best move is
A's best, the median Spearman rank correlation of its scores with A's over the valid
moves, the median share of A's best expected fall its best move achieves (points where
A sees none are left out) and the same pooled over the points (Σ achieved / Σ best:
points where nothing is at stake weigh nothing), with a random move's for reference;
the cheap rule step by step; and each rule's CPU seconds per decision (one thread).
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.stats import spearmanr
from threadpoolctl import threadpool_limits

from aslap.belief.extreme import (
    entropy,
    extreme_cells,
    extreme_distribution,
    field_covariance,
    gaussian_draws,
    latent_draws,
)
from aslap.belief.team import Team, TeamBelief
from aslap.config import MissionConfig, ScenarioConfig
from aslap.errors import InputError
from aslap.planning.goals import Goal
from aslap.planning.infogain import InfoGainPlanner
from aslap.planning.planners import neighbour_candidates
from aslap.sim.streams import plan_rng, trial_rng, trial_starts
from aslap.world.scenario import World, build_world

#: Gauss–Hermite nodes per field over a fantasised reading's predictive (direct rule).
NODES = 5
_KEY = 0xE27  # the entropy rule's draws, apart from every mission stream


@dataclass(frozen=True)
class Settings:
    """What one check runs: ``trials`` missions from ``seed``, the decision points at
    ``steps``, ``draws`` joint draws per bound estimate and ``direct_draws`` per direct
    one (0: none)."""

    trials: int = 10
    seed: int = 0
    steps: tuple[int, ...] = (5, 20, 40, 60)
    draws: int = 8192
    direct_draws: int = 0

    def __post_init__(self) -> None:
        if self.trials < 1:
            raise InputError(f"--trials must be at least 1, got {self.trials}")
        if not self.steps or min(self.steps) < 1:
            raise InputError(f"--steps must be steps ≥ 1, got {list(self.steps)}")
        if self.draws < 16:
            raise InputError(f"--draws must be at least 16, got {self.draws}")
        if self.direct_draws < 0 or 0 < self.direct_draws < 2:
            raise InputError(f"--direct-draws must be 0 (none) or ≥ 2, got {self.direct_draws}")


class ReadingDraws:
    """Joint draws of Ẑ for mission 0 and of one robot's candidate readings, under the
    belief's own model: each candidate reading observes each field it concerns (its own
    sensor's; with h_s the others' through a pseudo-reading) at a site whose value s has
    covariance C (n,) with the field and S with itself, with noise R; its innovation
    s − E[s] + e, e ~ N(0, R), is drawn jointly with the field (the fields independent).

    Parameters
    ----------
    belief : TeamBelief
        One mission's (B = 1); left untouched.
    robot : int
    cells : ndarray of shape (M,)
        The robot's candidate cells.
    draws : int
        D.
    rng : numpy.random.Generator
    """

    def __init__(self, belief: TeamBelief, robot: int, cells: np.ndarray, draws: int, rng):
        team, M = belief.team, len(cells)
        cells = np.asarray(cells, dtype=np.int64)[None, :]
        observed = belief.observations(np.full((1, M), team.sensors[robot]), cells, None)
        n = belief.world.grid.n_cells
        self.now = np.empty((draws, team.n_sensors, n))  # (D, S, n)
        self.site = np.zeros((draws, team.n_sensors, M))  # each reading's site value, centred
        self.kick = np.zeros((draws, team.n_sensors, M))  # its innovation: that plus noise
        self.gain = np.zeros((team.n_sensors, M, n))  # C / (S + R)
        self.var = np.ones((team.n_sensors, M))  # S + R: the innovation's variance
        self.active = np.zeros((team.n_sensors, M), dtype=bool)
        for t, f in enumerate(belief.fields):
            o = observed[t]
            C, S = f.covariances(o.sites)  # (1, M, n), (1, M, M)
            R = f.site_noise(o.sites)[0] + o.noise[0]
            joint = np.block([[field_covariance(f, 0), C[0].T], [C[0], S[0]]])
            d = gaussian_draws(joint, draws, rng, f"{team.names[t]}'s joint covariance")
            on = o.active[0]
            self.now[:, t] = f.mean[0] + d[:, :n]
            e = rng.standard_normal((draws, M)) * np.sqrt(R)  # the reading's noise
            self.site[:, t] = np.where(on, d[:, n:], 0.0)
            self.kick[:, t] = np.where(on, d[:, n:] + e, 0.0)
            self.var[t] = np.where(on, np.diag(S[0]) + R, 1.0)
            self.gain[t] = np.where(on[:, None], C[0] / self.var[t][:, None], 0.0)
            self.active[t] = on

    def after(self, j: int, innovation: np.ndarray) -> np.ndarray:
        """The draws conditioned pathwise on candidate j's readings with innovations
        ``innovation`` (S,) (their values minus their means; ignored for a field the
        reading does not concern): f + C (ι − kick)/(S + R) per field, (D, S, n)."""
        iota = np.where(self.active[:, j], innovation, 0.0)
        shift = iota[None, :] - self.kick[:, :, j]  # (D, S)
        return self.now + shift[..., None] * self.gain[None, :, j]


def direct_falls(draws: ReadingDraws, valid: np.ndarray, h, nodes: int = NODES) -> np.ndarray:
    """The entropy rule by fantasies: H(now) − E_ι[H(after reading ι)] for each valid
    candidate (NaN elsewhere), ``h`` the argmax's entropy of Ẑ draws (D, S, n), E_ι by
    Gauss–Hermite with ``nodes`` nodes per field the reading concerns."""
    t, w = np.polynomial.hermite_e.hermegauss(nodes)
    w = w / w.sum()
    h0 = h(draws.now)
    out = np.full(len(valid), np.nan)
    for j in np.flatnonzero(valid):
        fields = np.flatnonzero(draws.active[:, j])
        sd = np.sqrt(draws.var[fields, j])
        expected = 0.0
        for node in itertools.product(range(nodes), repeat=len(fields)):
            iota = np.zeros(len(draws.active))
            iota[fields] = sd * t[list(node)]
            expected += np.prod(w[list(node)]) * h(draws.after(j, iota))
        out[j] = h0 - expected
    return out


def bound_falls(draws: ReadingDraws, valid: np.ndarray, where: np.ndarray) -> np.ndarray:
    """The entropy rule by its symmetric form, for each valid candidate (NaN elsewhere).

    The expected fall of the argmax's entropy is the mutual information of the argmax
    X* and the reading r, I = H(r) − E H(r | X*) ≥ ½ log det Σ_r − ½ log det W: H(r)
    exact (r is Gaussian under the belief, Σ_r = S + R), and H(r | X* = x) at most a
    Gaussian's of the same covariance, log det concave, W = E_x Cov(r | X* = x) =
    Σ_r − B by the law of total covariance, B = Cov_x E[r | X* = x]. The reading's
    noise is independent of X*, so E[r | X* = x] is the site value's, E[s | X* = x]
    (Rao–Blackwellised over the noise): B from the draws' site values grouped by their
    argmax cell ``where`` (D,), the between-cells sum of squares less its expectation
    when the cells' means are equal ((K − 1) times the pooled within-cells covariance, K
    the cells hit), over D. One set of draws scores every candidate; no fantasy."""
    D = len(where)
    cells, group = np.unique(where, return_inverse=True)
    K = len(cells)
    out = np.full(len(valid), np.nan)
    if D - K < 2:
        return out  # a cell per draw: nothing within the cells to measure
    count = np.bincount(group, minlength=K)[:, None]
    for j in np.flatnonzero(valid):
        on = draws.active[:, j]
        s = draws.site[:, on, j]  # (D, a)
        means = np.stack([np.bincount(group, s[:, i], K) for i in range(s.shape[1])], 1)
        means /= count
        between = (means - s.mean(axis=0)) * np.sqrt(count)
        dev = s - means[group]
        B = (between.T @ between - (K - 1) / (D - K) * (dev.T @ dev)) / D
        scale = 1.0 / np.sqrt(draws.var[on, j])
        sign, logdet = np.linalg.slogdet(np.eye(len(scale)) - scale[:, None] * B * scale)
        out[j] = -0.5 * logdet if sign > 0 else np.nan
    return out


def entropy_falls(
    belief: TeamBelief, robot: int, positions: np.ndarray, draws: int, rng, direct: bool
) -> tuple[np.ndarray, np.ndarray]:
    """The entropy rule for one robot of mission 0 and its 8 neighbour moves (NaN where
    not valid): :func:`direct_falls` (``direct``) or :func:`bound_falls` from ``draws``
    joint draws; and which moves are valid (8,)."""
    cand, valid = neighbour_candidates(belief.world.grid, positions[:, [robot]])
    valid = valid[0, 0]
    fan = ReadingDraws(belief, robot, cand[0, 0], draws, rng)
    noise_seed = int(rng.integers(2**63))

    def phi(z: np.ndarray) -> np.ndarray:
        """φ of Ẑ draws z (D, S, n), g's noise the same each time (common numbers)."""
        return latent_draws(belief, 0, z, np.random.default_rng(noise_seed))

    if direct:

        def h(z: np.ndarray) -> float:
            return entropy(extreme_distribution(phi(z), upper=True))

        return direct_falls(fan, valid, h), valid
    return bound_falls(fan, valid, extreme_cells(phi(fan.now), upper=True)), valid


def decision(
    belief: TeamBelief, positions: np.ndarray, robot: int, settings: Settings, key
) -> dict:
    """Every rule at one decision point of mission 0: the cheap rule's scores, two
    replicates of each entropy estimate, the valid moves, and seconds per rule."""
    team, grid = belief.team, belief.world.grid
    tic = time.process_time()
    cheap = InfoGainPlanner(goal=Goal("max")).scores(belief, team, positions, grid, [robot])
    out = {"seconds": {"cheap": time.process_time() - tic}}
    runs = [("bound", settings.draws, False), ("direct", settings.direct_draws, True)]
    for name, draws, direct in runs:
        if not draws:
            continue
        for r in "ab":
            tic = time.process_time()
            rng = np.random.default_rng([*key, ord(r), int(direct), _KEY])
            out[f"{name}_{r}"], valid = entropy_falls(belief, robot, positions, draws, rng, direct)
            out["seconds"][name] = time.process_time() - tic
    out["valid"] = valid
    out["cheap"] = np.where(valid, cheap[0, 0], np.nan)
    return out


def sense(world: World, team: Team, cells: np.ndarray, rng) -> np.ndarray:
    """Line 8 for one mission: every robot's reading at ``cells`` (1, N), the truth
    plus its sensor's noise, (1, N)."""
    sd = np.sqrt(team.noise[team.sensors])
    return (world.truth[cells[0], team.sensors] + sd * rng.standard_normal(len(sd)))[None]


def run_check(world: World, settings: Settings) -> list[dict]:
    """Every decision point of ``settings`` on ``world``: one :func:`decision` each, with
    its trial, step and robot."""
    T = max(settings.steps)
    config = MissionConfig(horizon=T, planner="info-gain", goal="max")
    team = Team.of(world, config.robots_per_sensor)
    N = team.n_robots
    planner = InfoGainPlanner.from_config(config)
    starts = trial_starts(world.grid.n_cells, N, settings.trials, settings.seed)
    everyone = np.arange(N, dtype=np.int64)
    rows = []
    for k in range(settings.trials):
        noise, plans = trial_rng(settings.seed, k), plan_rng(settings.seed, k)
        belief = TeamBelief(world, team, config, 1)
        pos = starts[k : k + 1].copy()
        belief.observe(everyone, pos, sense(world, team, pos, noise), first=True)
        for t in range(1, T + 1):
            if t in settings.steps:
                robot = settings.steps.index(t) % N
                row = decision(belief, pos, robot, settings, (settings.seed, k, t))
                rows.append(row | {"trial": k, "step": t, "robot": robot})
            pos = planner.plan(belief, team, pos, world.grid, [plans])
            belief.observe(everyone, pos, sense(world, team, pos, noise))
    return rows


def compare(scores: np.ndarray, ref: np.ndarray) -> tuple[bool, float, float, float, float]:
    """One rule's scores against reference falls over the moves both score (finite):
    whether its best move is the reference's best (or as good), their Spearman ρ (NaN
    if either is constant), the share of the reference's best fall its best achieves
    (NaN where the reference sees no fall), that fall and the best."""
    ok = np.isfinite(scores) & np.isfinite(ref)
    s, r = scores[ok], ref[ok]
    pick, best = int(np.argmax(s)), int(np.argmax(r))
    rho = np.nan
    if len(s) > 1 and np.ptp(s) > 0 and np.ptp(r) > 0:
        rho = float(spearmanr(s, r).statistic)
    share = float(r[pick] / r[best]) if r[best] > 0 else np.nan
    return bool(r[pick] >= r[best]), rho, share, float(r[pick]), float(r[best])


def random_move(ref: np.ndarray) -> tuple[float, float, float, float, float]:
    """:func:`compare`'s numbers expected of a uniformly random valid move."""
    r = ref[np.isfinite(ref)]
    best = float(r.max())
    share = float(np.mean(r) / best) if best > 0 else np.nan
    return 1.0 / len(r), 0.0, share, float(np.mean(r)), best


def summarise(rows: list[dict]) -> list[dict]:
    """Per pair (scores, reference) that the rows hold: the share of decision points
    where the scores' best move is the reference's, the median Spearman ρ, the median
    share of the best fall, the pooled share, and how many points had no fall."""
    have = set(rows[0]) if rows else set()
    pairs = [("cheap", "bound_a"), ("bound_b", "bound_a"), ("random", "bound_a")]
    if "direct_a" in have:
        pairs += [("cheap", "direct_a"), ("direct_b", "direct_a"), ("random", "direct_a")]
        pairs += [("direct_a", "bound_a")]
    out = []
    for scores, ref in pairs:
        got = np.array(
            [
                random_move(r[ref]) if scores == "random" else compare(r[scores], r[ref])
                for r in rows
            ]
        )
        out.append(
            {
                "scores": scores,
                "reference": ref,
                "agree": float(np.mean(got[:, 0])),
                "spearman": _nanmedian(got[:, 1]),
                "share": _nanmedian(got[:, 2]),
                "pooled": float(got[:, 3].sum() / got[:, 4].sum())
                if got[:, 4].sum() > 0
                else np.nan,
                "no_fall": int((got[:, 4] <= 0).sum()),
            }
        )
    return out


def _nanmedian(x: np.ndarray) -> float:
    return float(np.nanmedian(x)) if np.isfinite(x).any() else np.nan


NAMES = {
    "cheap": "cheap rule",
    "bound_a": "entropy bound A",
    "bound_b": "entropy bound B",
    "direct_a": "entropy direct A",
    "direct_b": "entropy direct B",
    "random": "a random move",
}


def table(rows: list[dict], settings: Settings, world: World) -> str:
    """The check as markdown: the settings, one line per pair of :func:`summarise`, the
    cheap rule against bound A step by step, and the CPU seconds per decision of each
    rule (median)."""
    seconds = {k: float(np.median([r["seconds"][k] for r in rows])) for k in rows[0]["seconds"]}
    best = np.median([np.nanmax(r["bound_a"]) for r in rows])
    direct = f"; {settings.direct_draws} per direct estimate" if settings.direct_draws else ""
    lines = [
        f"Goal max, {world.grid.n_cells} cells: {settings.trials} trials "
        f"(seed {settings.seed}), steps {', '.join(map(str, settings.steps))}: {len(rows)} "
        f"decision points of one robot's 8 moves. {settings.draws} joint draws per bound "
        f"estimate{direct}. Median best expected entropy fall (bound A): {best:.4f} nats.",
        "",
        "| scores | against | best = its best | Spearman ρ (median) | share of its best "
        "fall (median) | share pooled | points without a fall |",
        "|---|---|---|---|---|---|---|",
    ]
    for s in summarise(rows):
        lines.append(
            f"| {NAMES[s['scores']]} | {NAMES[s['reference']]} | {s['agree']:.2f} | "
            f"{s['spearman']:.2f} | {s['share']:.2f} | {s['pooled']:.2f} | {s['no_fall']} |"
        )
    lines += [
        "",
        "| step | points | median best fall (A), nats | cheap: best = A's | cheap: share "
        "pooled | B: share pooled | random: share pooled |",
        "|---|---|---|---|---|---|---|",
    ]
    for step in settings.steps:
        some = [r for r in rows if r["step"] == step]
        if not some:
            continue
        by = {x["scores"]: x for x in summarise(some) if x["reference"] == "bound_a"}
        fall = np.median([np.nanmax(r["bound_a"]) for r in some])
        lines.append(
            f"| {step} | {len(some)} | {fall:.4f} | {by['cheap']['agree']:.2f} | "
            f"{by['cheap']['pooled']:.2f} | {by['bound_b']['pooled']:.2f} | "
            f"{by['random']['pooled']:.2f} |"
        )
    lines += ["", "| rule | CPU seconds per decision (median) |", "|---|---|"]
    lines += [f"| {k} | {v:.4f} |" for k, v in seconds.items()]
    return "\n".join(lines) + "\n"


class _Parser(argparse.ArgumentParser):
    """argparse, its errors one line (``error: …``) and exit 2."""

    def error(self, message: str):
        print(f"error: {message}", file=sys.stderr)
        raise SystemExit(2)


def main(argv: list[str] | None = None) -> int:
    ap = _Parser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=Settings.trials)
    ap.add_argument("--seed", type=int, default=Settings.seed)
    ap.add_argument("--steps", default=",".join(map(str, Settings.steps)))
    ap.add_argument("--draws", type=int, default=Settings.draws)
    ap.add_argument("--direct-draws", type=int, default=Settings.direct_draws)
    ap.add_argument("--out", type=Path, default=None)
    args = ap.parse_args(argv)
    try:
        try:
            steps = tuple(sorted({int(v) for v in args.steps.split(",")}))
        except ValueError:
            raise InputError(
                f"--steps must be whole numbers separated by commas, got {args.steps!r}"
            ) from None
        settings = Settings(args.trials, args.seed, steps, args.draws, args.direct_draws)
        if args.out is not None and not args.out.parent.is_dir():
            raise InputError(f"--out {args.out}: there is no folder {args.out.parent}")
        world = build_world(ScenarioConfig(data="lac-hertel"))
    except InputError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    with threadpool_limits(1):
        text = table(run_check(world, settings), settings, world)
    print(text, end="")
    if args.out is not None:
        args.out.write_text(text, encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
