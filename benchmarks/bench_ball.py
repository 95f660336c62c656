"""Ball reconstruction against a real tracked ball: every ballplay clip (../shared/data/ballplay).

For each clip the ball is solved from the hands alone (core.ballsolve.solve_ball on BodyPoints of
the joint world positions) and compared with the tracked ball and the source's hand-ball contact
flag. Per group (dribble = run, lrun, back, turnhook, lleg...; layup; shot; pick; catch; rebound):
- solved: fraction of frames with a ball position; ball error median / p90 over the solved frames;
- bounces: found / real / matched within 0.1 s, median timing error of the matched ones (ms);
  real bounces are the tracked ball's low points within 5 cm of the floor;
- contacts: precision / recall of "a hand touches the ball" (solved ball within radius + margin of
  a palm, core.contacts.ball_contacts) against the source flag, each frame matched within +-2 frames;
- catches / releases: onsets / ends of the source's contact runs matched by ours within +-2 frames;
- flights: shot and layup clips, median error over the first 0.5 s after the last release, or
  "unsolved" when the solver reports those frames unsolved;
- labels: per-frame agreement of dribble, hold, shoot (core.labels.auto_labels) between ours and
  the same labels computed from the tracked ball and the source contacts (a hand touches when the
  flag is set and its palm is within radius + 0.1 m of the tracked ball).

Run: python benchmarks/bench_ball.py [--clips SUBSTRING ...] [--per-clip] [--plot OUT.png]
Prints numbers only; nothing is asserted (tests/test_ball_real.py asserts the targets).
"""
from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from addon.core.ball import BALL_RADIUS_M  # noqa: E402
from addon.core.ballsolve import solve_ball  # noqa: E402
from addon.core.contacts import (ContactSettings, body_points_from_positions, flagged_hands,  # noqa: E402
                                 known_ball_contacts)
from addon.core.labels import LABELS, auto_labels  # noqa: E402

BALLPLAY = REPO.parent / "shared" / "data" / "ballplay"
DRIBBLE_GROUPS = ("run", "lrun", "back", "turnhook", "lleg")
GROUP_ORDER = ("dribble", "layup", "shot", "pick", "catch", "rebound")
TOLERANCE_FRAMES = 2  # at 60 fps
BOUNCE_MATCH_S = 0.1
FLIGHT_WINDOW_S = 0.5
TRUE_BOUNCE_GAP_M = 0.05  # the tracked ball's low point within this of the floor is a bounce


def group_of(path: Path) -> str:
    source = path.name.split("__")[0]
    if source.startswith(DRIBBLE_GROUPS):
        return "dribble"
    for g in GROUP_ORDER:
        if source.startswith(g):
            return g
    return source


@dataclass
class ClipData:
    name: str
    group: str
    positions: np.ndarray
    names: list
    parents: np.ndarray
    ball: np.ndarray
    contact: np.ndarray
    fps: float


def load(path: Path) -> ClipData:
    d = np.load(path, allow_pickle=False)
    return ClipData(path.stem, group_of(path), d["positions"].astype(np.float64), [str(n) for n in d["names"]],
                    d["parents"], d["ball"].astype(np.float64), d["contact"].astype(bool), float(d["fps"]))


def ballplay_clips(filters=()) -> list[ClipData]:
    paths = sorted(BALLPLAY.glob("*.npz"))
    if not paths:
        raise FileNotFoundError(f"no ballplay clips in {BALLPLAY}")
    return [load(p) for p in paths if not filters or any(f in p.name for f in filters)]


def points_of(c: ClipData):
    return body_points_from_positions(c.positions, c.names, c.parents, c.fps)


def near(mask: np.ndarray, tol: int) -> np.ndarray:
    """True where `mask` is True within +-tol frames."""
    out = mask.copy()
    for k in range(1, tol + 1):
        out[k:] |= mask[:-k]
        out[:-k] |= mask[k:]
    return out


def edges(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(onsets, ends) of True runs, leaving out a run already on at the first / still on at the last frame."""
    d = np.diff(mask.astype(np.int8))
    return np.flatnonzero(d == 1) + 1, np.flatnonzero(d == -1)


def match(found, real, tol) -> list[tuple[float, float]]:
    """Greedy one-to-one pairs (found, real) within tol."""
    pairs, used = [], set()
    for r in real:
        best = None
        for i, f in enumerate(found):
            if i not in used and abs(f - r) <= tol and (best is None or abs(f - r) < abs(found[best] - r)):
                best = i
        if best is not None:
            used.add(best)
            pairs.append((found[best], r))
    return pairs


def true_bounces(c: ClipData, points) -> np.ndarray:
    h = points.height(c.ball)
    low = np.flatnonzero((h[1:-1] < h[:-2]) & (h[1:-1] <= h[2:])) + 1
    low = low[h[low] < BALL_RADIUS_M + TRUE_BOUNCE_GAP_M]
    # the tracked ball lying on the floor (before a pick-up) has flat low points: keep moving ones
    speed = np.abs(np.gradient(h)) * c.fps
    vz_before = np.array([speed[max(f - 3, 0)] for f in low])
    return low[vz_before > 0.5].astype(float)


def true_hand_contacts(c: ClipData, points) -> np.ndarray:
    return flagged_hands(points, c.ball, c.contact)


@dataclass
class ClipResult:
    name: str
    group: str
    frames: int
    solved: int
    errors: np.ndarray
    bounces: tuple  # (found, real, matched, timing errors ms list)
    contact_tp_p: int
    contact_p: int
    contact_tp_r: int
    contact_r: int
    catches: tuple  # (matched, real)
    releases: tuple
    flight: float | str | None  # median error over the first 0.5 s, "unsolved", or None (no flight)
    labels: dict = field(default_factory=dict)  # label -> (agreeing frames, frames)
    refused: str | None = None


def evaluate(c: ClipData) -> ClipResult:
    points = points_of(c)
    try:
        sol = solve_ball(points, c.fps)
    except Exception as exc:  # a refusal is a measured outcome here
        return ClipResult(c.name, c.group, len(c.ball), 0, np.zeros(0), (0, 0, 0, []), 0, 0, 0, 0, (0, 0), (0, 0),
                          None, refused=str(exc))
    F = len(c.ball)
    solved = ~np.isnan(sol.positions).any(axis=1)
    errors = np.linalg.norm(sol.positions[solved] - c.ball[solved], axis=1)
    # contacts from our ball, the way core.analysis computes them
    ours_hands = known_ball_contacts(points, sol.positions, ContactSettings(), sol.resting)[:, :2]
    ours = ours_hands.any(axis=1)
    truth = c.contact
    tp_p = int(np.sum(ours & near(truth, TOLERANCE_FRAMES)))
    tp_r = int(np.sum(truth & near(ours, TOLERANCE_FRAMES)))
    found_b = [b for _, _, *bs in sol.flights for b in bs]
    real_b = true_bounces(c, points)
    pairs = match(found_b, real_b, BOUNCE_MATCH_S * c.fps)
    timing = [1000 * abs(f - r) / c.fps for f, r in pairs]
    on_t, off_t = edges(truth)
    on_o, off_o = edges(ours)
    catches = (len(match(list(on_o), list(on_t), TOLERANCE_FRAMES)), len(on_t))
    releases = (len(match(list(off_o), list(off_t), TOLERANCE_FRAMES)), len(off_t))
    flight = None
    if c.group in ("shot", "layup") and len(off_t):
        lo = int(off_t[-1]) + 1
        window = np.arange(lo, min(lo + int(FLIGHT_WINDOW_S * c.fps), F))
        ok = solved[window]
        flight = (float(np.median(np.linalg.norm(sol.positions[window[ok]] - c.ball[window[ok]], axis=1)))
                  if ok.mean() >= 0.5 else "unsolved")
    true_labels = auto_labels(points.root, c.ball, true_hand_contacts(c, points), c.fps, points.floor_at(c.ball))
    ball_or_root = np.where(solved[:, None], sol.positions, points.root)
    our_labels = auto_labels(points.root, np.where(solved[:, None], sol.positions, np.nan), ours_hands, c.fps,
                             points.floor_at(ball_or_root))
    labels = {}
    for name in ("dribble", "hold", "shoot"):
        k = LABELS.index(name)
        labels[name] = (int(np.sum((true_labels[:, k] > 0.5) == (our_labels[:, k] > 0.5))), F)
    return ClipResult(c.name, c.group, F, int(solved.sum()), errors, (len(found_b), len(real_b), len(pairs), timing),
                      tp_p, int(ours.sum()), tp_r, int(truth.sum()), catches, releases, flight, labels)


@dataclass
class Summary:
    clips: int
    refused: int
    solved: float
    median: float
    p90: float
    bounces: tuple
    bounce_ms: float
    precision: float
    recall: float
    catches: tuple
    releases: tuple
    flights: list
    labels: dict


def summarise(results: list[ClipResult]) -> Summary:
    errors = np.concatenate([r.errors for r in results]) if results else np.zeros(0)
    frames = sum(r.frames for r in results)

    def ratio(a, b):
        return a / b if b else float("nan")

    timing = [t for r in results for t in r.bounces[3]]
    labels = {}
    for name in ("dribble", "hold", "shoot"):
        labels[name] = ratio(sum(r.labels.get(name, (0, 0))[0] for r in results),
                             sum(r.labels.get(name, (0, 0))[1] for r in results))
    return Summary(
        clips=len(results), refused=sum(r.refused is not None for r in results),
        solved=ratio(sum(r.solved for r in results), frames),
        median=float(np.median(errors)) if len(errors) else float("nan"),
        p90=float(np.percentile(errors, 90)) if len(errors) else float("nan"),
        bounces=tuple(sum(r.bounces[k] for r in results) for k in range(3)),
        bounce_ms=float(np.median(timing)) if timing else float("nan"),
        precision=ratio(sum(r.contact_tp_p for r in results), sum(r.contact_p for r in results)),
        recall=ratio(sum(r.contact_tp_r for r in results), sum(r.contact_r for r in results)),
        catches=tuple(sum(r.catches[k] for r in results) for k in range(2)),
        releases=tuple(sum(r.releases[k] for r in results) for k in range(2)),
        flights=[r.flight for r in results if r.flight is not None], labels=labels)


def format_row(label: str, s: Summary) -> str:
    flights = ", ".join(f if isinstance(f, str) else f"{f:.2f}" for f in s.flights) or "-"
    return (f"{label:<16} {s.clips:>3} {s.refused:>3} {s.solved:>6.2f} {s.median:>6.3f} {s.p90:>6.3f} "
            f"{s.bounces[0]:>3}/{s.bounces[1]:<3}/{s.bounces[2]:<3} {s.bounce_ms:>5.0f} "
            f"{s.precision:>5.2f} {s.recall:>5.2f} {s.catches[0]:>3}/{s.catches[1]:<3} "
            f"{s.releases[0]:>3}/{s.releases[1]:<3} {s.labels['dribble']:>5.2f} {s.labels['hold']:>5.2f} "
            f"{s.labels['shoot']:>5.2f}  {flights}")


HEADER = (f"{'group':<16} {'n':>3} {'ref':>3} {'solved':>6} {'med m':>6} {'p90 m':>6} {'bounce f/r/m':>11} "
          f"{'ms':>5} {'prec':>5} {'rec':>5} {'catch':>7} {'release':>7} {'drib':>5} {'hold':>5} {'shoot':>5}  "
          f"flights (m, first 0.5 s)")


def groups(results: list[ClipResult]) -> dict[str, list[ClipResult]]:
    out = {g: [r for r in results if r.group == g] for g in GROUP_ORDER}
    out["dribble+layup+shot"] = [r for r in results if r.group in ("dribble", "layup", "shot")]
    out["all"] = list(results)
    return {k: v for k, v in out.items() if v}


def plot_clips(clips: list[ClipData], out: Path) -> None:
    """One panel per clip: the tracked and the solved ball's height, both palms, the source flag and
    our contacts, so a wrong hand, a missed bounce or a late catch shows at a glance."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(len(clips), 1, figsize=(10, 2.4 * len(clips)), squeeze=False)
    for ax, c in zip(axes[:, 0], clips):
        points = points_of(c)
        sol = solve_ball(points, c.fps)
        t = np.arange(len(c.ball)) / c.fps
        ours = known_ball_contacts(points, sol.positions, ContactSettings(), sol.resting)[:, :2].any(axis=1)
        ax.fill_between(t, 0, 1.6, where=c.contact.astype(bool), color="0.88", step="mid", label="source contact")
        ax.fill_between(t, 1.6, 1.75, where=ours, color="tab:green", step="mid", label="our contact")
        ax.plot(t, points.height(points.palms[:, 0]), color="tab:blue", lw=1, label="left palm")
        ax.plot(t, points.height(points.palms[:, 1]), color="tab:red", lw=1, label="right palm")
        ax.plot(t, points.height(c.ball), color="black", lw=1.6, label="tracked ball")
        ax.plot(t, points.height(sol.positions), color="tab:orange", lw=1.6, ls="--", label="solved ball")
        err = np.linalg.norm(sol.positions - c.ball, axis=1)
        ax.set_title(f"{c.name}: error median {np.nanmedian(err):.3f} m, unsolved {int(np.isnan(err).sum())} frames",
                     fontsize=9, loc="left")
        ax.set_ylim(0, 1.8)
        ax.set_ylabel("height m")
    axes[0, 0].legend(fontsize=7, ncol=6, loc="upper right")
    axes[-1, 0].set_xlabel("seconds")
    fig.tight_layout()
    fig.savefig(out, dpi=80)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--clips", nargs="*", default=(), help="only clips whose file name contains one of these")
    parser.add_argument("--per-clip", action="store_true")
    parser.add_argument("--plot", metavar="PNG", help="also plot the chosen clips' ball heights into this image")
    args = parser.parse_args(argv)
    if args.plot:
        plot_clips(ballplay_clips(args.clips), Path(args.plot))
    results = [evaluate(c) for c in ballplay_clips(args.clips)]
    print(HEADER)
    if args.per_clip:
        for r in results:
            print(format_row(r.name[:16], summarise([r])) + (f"  REFUSED: {r.refused}" if r.refused else ""))
        print()
    for name, rs in groups(results).items():
        print(format_row(name, summarise(rs)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
