"""Per-gait-cycle timing features and a shrinkage LDA for bench_style.py (an independent style recogniser).

Nothing here comes from the code it judges. Forward kinematics and joint roles are those of
naturalness_measures.py (raw BVH channels, a name table). The contact rule is the form of its
own (issue 9), applied to a whole take instead of a loop: a foot is down while its ankle or toe
is within 3 % L of that joint's planted level (its 5th-percentile height over the clip) and
slower than 1.5 L/s (central differences), with a 0.1 s median filter (L: hip-to-ankle leg
length at frame 0). The speed bound is not naturalness_measures' 0.2 L/s: on the real 30 fps
walks a foot that has just struck still rolls (and a central difference at the strike frame
still sees the swing), so 0.2 L/s finds foot flat instead of the strike: stance 0.39-0.53 and no
double support at all in 6 of 7 styles, which no walk has; at 1.5 L/s stance is 0.53-0.66 and
double support 0.04-0.31 (normal 0.60 / 0.18, as gait studies report). Synthetic walks
(locomotion.samples.synth), whose feet land softly, then read 0.04-0.11 long in stance.

Cycles: a left strike is a frame where the left foot's contact starts (down, not down the frame
before); a cycle runs from one left strike to the next. Partial cycles at the ends are dropped
(they have no strike on one side). On real takes, cycles are kept only if they hold a right
strike and last 0.7-1.4x the take's median cycle (gait initiation and termination are left out).

Features per cycle (times in cycle fractions, the left strike at 0; "harmonic phase": the time of
the peak of the first (k=1) or second (k=2) Fourier harmonic of the curve over the cycle,
resampled to 64 points after removing the straight line joining its two ends; a "lag" of a behind
b is the difference of their harmonic phases, positive when a peaks later):

    cadence            steps per minute, 120 / cycle duration
    stance_L, stance_R share of the cycle each foot is down
    double_support     share of the cycle both feet are down
    right_strike       the right strike's place in the left cycle (about 0.5)
    push_off           share of the cycle a toe is down while its ankle is not, mean of both feet
    speed_cv           pelvis forward speed: standard deviation over mean
    speed_phase        pelvis forward speed, k=2 phase (period 0.5)
    bob_phase          pelvis height, k=2 phase (period 0.5)
    sway_phase         pelvis lateral position (to the left), k=1 phase
    wrist_ankle_L/R    each wrist's forward swing (relative to the pelvis) lagging the opposite ankle's, k=1
    wrist_elbow_L/R    each forearm's forward swing (wrist - elbow) lagging its upper arm's (elbow - shoulder), k=1
    ankle_phase_L/R    each ankle's forward swing relative to the pelvis, k=1 phase after its own foot's strike
    head_nod           head pitch (world rotation about the lateral axis, from its cycle mean) lagging the
                       pelvis bob, k=2
    head_bob           head height lagging the pelvis height, k=2
    head_sway          head lateral position lagging the pelvis's, k=1
    twist_phase        shoulder line's yaw against the hip line's (signed angle on the ground), k=1 phase

Pose sizes (amplitudes, lengths, angles) are left out on purpose: the transfer keeps the input's
poses. Phases and lags are circular (period 1 or 0.5 cycle): `StyleLDA` encodes each as its
wrapped difference from the training cycles' circular mean, so wrap-around does not break it.

StyleLDA: features encoded and standardised on the training cycles, pooled within-class
covariance shrunk toward its diagonal, S = (1 - a) W + a diag(W), equal priors. log-posteriors
are -d^2/2 soft-maxed over classes, d the Mahalanobis distance in S to a class mean; a take or an
output is classified by the mean log-posterior over its cycles.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.ndimage import median_filter
from scipy.spatial.transform import Rotation

from naturalness_measures import fk, roles

FEATURES = ("cadence", "stance_L", "stance_R", "double_support", "right_strike", "push_off",
            "speed_cv", "speed_phase", "bob_phase", "sway_phase",
            "wrist_ankle_L", "wrist_ankle_R", "wrist_elbow_L", "wrist_elbow_R",
            "ankle_phase_L", "ankle_phase_R", "head_nod", "head_bob", "head_sway", "twist_phase")
# Period (cycle fractions) of each circular feature; 0 = an ordinary number.
PERIODS = np.array([0, 0, 0, 0, 1.0, 0, 0, 0.5, 0.5, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 0.5, 0.5, 1.0, 1.0])
GROUPS = {"cadence": ("cadence",),
          "contacts": ("stance_L", "stance_R", "double_support", "right_strike", "push_off"),
          "pelvis speed": ("speed_cv", "speed_phase"),
          "pelvis bob+sway": ("bob_phase", "sway_phase"),
          "wrist-ankle lags": ("wrist_ankle_L", "wrist_ankle_R"),
          "elbow-wrist lags": ("wrist_elbow_L", "wrist_elbow_R"),
          "ankle phases": ("ankle_phase_L", "ankle_phase_R"),
          "head lags": ("head_nod", "head_bob", "head_sway"),
          "shoulder twist": ("twist_phase",)}
SAMPLES = 64
CONTACT_HEIGHT, CONTACT_SPEED, CONTACT_WINDOW_S = 0.03, 1.5, 0.1


def wrap(values, period):
    """Values wrapped into [-period/2, period/2) where period > 0; unchanged where it is 0."""
    values = np.asarray(values, dtype=float)
    period = np.broadcast_to(np.asarray(period, dtype=float), values.shape)
    safe = np.where(period > 0, period, 1.0)
    return np.where(period > 0, (values + safe / 2) % safe - safe / 2, values)


def circular_mean(values, period, axis=0):
    """Mean along `axis`, circular (in [0, period)) where period > 0; NaNs ignored."""
    values = np.asarray(values, dtype=float)
    period = np.asarray(period, dtype=float)
    safe = np.where(period > 0, period, 1.0)
    angle = 2 * np.pi * values / safe
    c, s = np.nanmean(np.cos(angle), axis=axis), np.nanmean(np.sin(angle), axis=axis)
    circ = (np.arctan2(s, c) / (2 * np.pi) * safe) % safe
    return np.where(period > 0, circ, np.nanmean(values, axis=axis))


def harmonic_phase(curve: np.ndarray, k: int) -> float:
    """Time (cycle fraction in [0, 1/k)) of the peak of the k-th harmonic of a curve sampled over one cycle,
    both ends included; the straight line joining the ends is removed first (real cycles do not close)."""
    curve = np.asarray(curve, dtype=float)
    t = np.linspace(0.0, curve.size - 1, SAMPLES + 1)
    c = np.interp(t, np.arange(curve.size), curve)
    c = (c - np.linspace(c[0], c[-1], SAMPLES + 1))[:-1]
    coefficient = np.fft.rfft(c)[k]
    if abs(coefficient) < 1e-12 * max(np.abs(c).max(), 1e-300) or not np.isfinite(coefficient):
        return float("nan")
    return float((-np.angle(coefficient) / (2 * np.pi * k)) % (1.0 / k))


def lag(a: np.ndarray, b: np.ndarray, k: int) -> float:
    """Cycle fraction by which curve a's k-th harmonic trails b's, wrapped into [-1/(2k), 1/(2k))."""
    return float(wrap(harmonic_phase(a, k) - harmonic_phase(b, k), 1.0 / k))


def onsets(down: np.ndarray) -> np.ndarray:
    """Frames where a contact starts (down, not down the frame before)."""
    down = np.asarray(down, dtype=bool)
    return np.flatnonzero(down[1:] & ~down[:-1]) + 1


@dataclass
class Kinematics:
    """One clip's world positions, rotations, roles, axes and contacts."""

    positions: np.ndarray
    matrices: np.ndarray
    roles: dict
    fps: float
    up: int
    sign: float
    leg: float
    down: dict = field(default_factory=dict)        # side -> (F,) foot down (ankle or toe)
    ankle_down: dict = field(default_factory=dict)
    toe_down: dict = field(default_factory=dict)


def kinematics(motion) -> Kinematics:
    """FK and the contact rule on a whole clip (no wrap-around: a take is not a loop)."""
    positions, matrices = fk(motion)
    r = roles(motion.skeleton.names)
    fps = 1.0 / motion.frame_time
    head_minus_foot = positions[0, r["head"]] - positions[0, r["l_ankle"]]
    up = int(np.argmax(np.abs(head_minus_foot)))
    sign = float(np.sign(head_minus_foot[up]))
    leg = float(np.linalg.norm(positions[0, r["l_knee"]] - positions[0, r["l_hip"]])
                + np.linalg.norm(positions[0, r["l_ankle"]] - positions[0, r["l_knee"]]))
    kin = Kinematics(positions, matrices, r, fps, up, sign, leg)
    window = max(1, int(round(CONTACT_WINDOW_S * fps))) | 1
    for side in "lr":
        flags = {}
        for joint in ("ankle", "toe"):
            track = positions[:, r[f"{side}_{joint}"]]
            height = track[:, up] * sign
            level = np.percentile(height, 5)
            speed = np.linalg.norm(np.gradient(track, axis=0), axis=1) * fps / leg
            flags[joint] = (height - level < CONTACT_HEIGHT * leg) & (speed < CONTACT_SPEED)
        smooth = lambda x: median_filter(x.astype(np.uint8), size=window, mode="nearest").astype(bool)  # noqa: E731
        kin.down[side] = smooth(flags["ankle"] | flags["toe"])
        kin.ankle_down[side] = smooth(flags["ankle"])
        kin.toe_down[side] = smooth(flags["toe"])
    return kin


@dataclass
class CycleSet:
    """The features (n, 20) of a clip's cycles, their [start, end) frames and why others were dropped."""

    features: np.ndarray
    spans: list
    dropped: dict


def cycle_features(motion, *, real: bool = True, kin: Kinematics | None = None) -> CycleSet:
    """Timing features of every whole cycle (left strike to left strike) of a clip.

    real: a take (cycles outside 0.7-1.4x the median length are dropped); False for a looped clip,
    whose cycles are all kept.
    """
    kin = kin or kinematics(motion)
    left, right = onsets(kin.down["l"]), onsets(kin.down["r"])
    spans = list(zip(left[:-1], left[1:]))
    dropped = {"no right strike": 0, "length": 0}
    if real and spans:
        median = np.median([e - s for s, e in spans])
        keep = [(s, e) for s, e in spans if 0.7 * median <= e - s <= 1.4 * median]
        dropped["length"] = len(spans) - len(keep)
        spans = keep
    rows, kept = [], []
    for s, e in spans:
        strikes = right[(right > s) & (right < e)]
        if strikes.size == 0:
            dropped["no right strike"] += 1
            continue
        rows.append(_one_cycle(kin, int(s), int(e), int(strikes[0])))
        kept.append((int(s), int(e)))
    features = np.array(rows, dtype=float).reshape(-1, len(FEATURES))
    return CycleSet(features, kept, dropped)


def _one_cycle(kin: Kinematics, s: int, e: int, right_strike: int) -> list[float]:
    p, r, up = kin.positions, kin.roles, kin.up
    frames = e - s
    inside = slice(s, e)            # the cycle's frames, for shares
    closed = slice(s, e + 1)        # both ends, for curves
    pelvis = p[:, r["pelvis"]]
    flat = [a for a in range(3) if a != up]
    travel = np.zeros(3)
    travel[flat] = pelvis[e, flat] - pelvis[s, flat]
    forward = travel / max(np.linalg.norm(travel), 1e-12)
    vertical = np.zeros(3)
    vertical[up] = kin.sign
    lateral = np.cross(vertical, forward)
    if np.mean((p[closed, r["l_hip"]] - p[closed, r["r_hip"]]) @ lateral) < 0:
        lateral = -lateral          # lateral points to the walker's left

    def rel(role, axis, to="pelvis"):
        return (p[closed, r[role]] - p[closed, r[to]]) @ axis

    dl, dr = kin.down["l"][inside], kin.down["r"][inside]
    push = np.mean([np.mean(kin.toe_down[side][inside] & ~kin.ankle_down[side][inside]) for side in "lr"])
    speed = np.gradient(pelvis @ forward)[closed] * kin.fps
    height = pelvis[closed] @ vertical
    sway = pelvis[closed] @ lateral
    right_place = (right_strike - s) / frames

    head = kin.matrices[closed, r["head"]]
    mean = Rotation.from_matrix(head).mean().as_matrix()
    nod = Rotation.from_matrix(head @ mean.T).as_rotvec() @ lateral

    def ground_angle(a, b):
        v = p[closed, r[b]] - p[closed, r[a]]
        return np.arctan2(v @ lateral, v @ forward)

    twist = np.unwrap(ground_angle("l_shoulder", "r_shoulder") - ground_angle("l_hip", "r_hip"))
    return [
        120.0 * kin.fps / frames,
        dl.mean(), dr.mean(), (dl & dr).mean(), right_place, push,
        speed[:-1].std() / max(abs(speed[:-1].mean()), 1e-12),
        harmonic_phase(speed, 2), harmonic_phase(height, 2), harmonic_phase(sway, 1),
        lag(rel("l_wrist", forward), rel("r_ankle", forward), 1),
        lag(rel("r_wrist", forward), rel("l_ankle", forward), 1),
        lag(rel("l_wrist", forward, "l_elbow"), rel("l_elbow", forward, "l_shoulder"), 1),
        lag(rel("r_wrist", forward, "r_elbow"), rel("r_elbow", forward, "r_shoulder"), 1),
        harmonic_phase(rel("l_ankle", forward), 1),
        float(wrap(harmonic_phase(rel("r_ankle", forward), 1) - right_place, 1.0) % 1.0),
        lag(nod, height, 2),
        lag(p[closed, r["head"]] @ vertical, height, 2),
        lag(p[closed, r["head"]] @ lateral, sway, 1),
        harmonic_phase(twist, 1),
    ]


# ------------------------------------------------------------------ the recogniser

def encode(features: np.ndarray, reference: np.ndarray, periods: np.ndarray = PERIODS) -> np.ndarray:
    """Circular columns as their wrapped difference from `reference`; ordinary ones as they are."""
    features = np.asarray(features, dtype=float)
    return np.where(periods > 0, wrap(features - reference, periods), features)


class StyleLDA:
    """Shrinkage LDA with equal priors on timing features (see the module docstring).

    fit(X, y, extra=(X2, g2)): X2 are cycles of other groups (e.g. takes of other styles) that join the
    standardisation and the pooled within-class covariance (each group centred on its own mean) but are
    not classes of the decision.
    """

    def __init__(self, shrinkage: float = 0.2, periods: np.ndarray = PERIODS):
        self.shrinkage = float(shrinkage)
        self.periods = np.asarray(periods, dtype=float)

    def fit(self, X, y, extra=None) -> "StyleLDA":
        X, y = np.asarray(X, dtype=float), np.asarray(y)
        every, labels = X, [f"class:{v}" for v in y]
        if extra is not None and len(extra[0]):
            every = np.vstack([X, np.asarray(extra[0], dtype=float)])
            labels = labels + [f"extra:{v}" for v in extra[1]]
        labels = np.array(labels)
        self.reference = circular_mean(every, self.periods)
        z = encode(every, self.reference, self.periods)
        self.center = np.nanmean(z, axis=0)
        spread = np.nanstd(z, axis=0)
        self.scale = np.where(spread > 1e-12, spread, 1.0)
        z = self._standard(z)
        groups = np.unique(labels)
        residual = np.vstack([z[labels == g] - z[labels == g].mean(axis=0) for g in groups])
        within = residual.T @ residual / max(len(z) - len(groups), 1)
        self.within = within
        self.covariance = (1 - self.shrinkage) * within + self.shrinkage * np.diag(np.diag(within))
        self.precision = np.linalg.inv(self.covariance)
        self.classes = np.unique(y)
        zc = z[: len(X)]
        self.means = np.array([zc[y == c].mean(axis=0) for c in self.classes])
        return self

    def add_references(self, groups: dict) -> "StyleLDA":
        """Means (in the fitted space) of other real clips' cycles, name -> (n, 20): extra places a real walk may be
        near (`nearest`), not classes."""
        self.references = {name: self.transform(X).mean(axis=0) for name, X in groups.items() if len(X)}
        return self

    def nearest(self, X, classes=None) -> np.ndarray:
        """Per cycle, the Mahalanobis distance (n,) to the nearest class mean (of `classes`, default all) or
        reference mean."""
        keep = [k for k, c in enumerate(self.classes) if classes is None or c in classes]
        means = np.vstack([self.means[keep]] + [m[None] for m in getattr(self, "references", {}).values()])
        d = self.transform(X)[:, None, :] - means[None]
        return np.sqrt(np.maximum(np.einsum("nki,ij,nkj->nk", d, self.precision, d), 0.0)).min(axis=1)

    def parts(self, X, cls) -> np.ndarray:
        """Each feature's part (n, 20) of the squared distance of each cycle to class `cls`'s mean:
        d_i (S^-1 d)_i, summing to d^2 over the features (a part can be negative where features correlate)."""
        d = self.transform(X) - self.means[list(self.classes).index(cls)]
        return d * (d @ self.precision)

    def _standard(self, z: np.ndarray) -> np.ndarray:
        z = (z - self.center) / self.scale
        return np.where(np.isfinite(z), z, 0.0)     # a missing phase counts as the average

    def transform(self, X) -> np.ndarray:
        """Encoded, standardised features (n, 20)."""
        return self._standard(encode(np.atleast_2d(np.asarray(X, dtype=float)), self.reference, self.periods))

    def distances(self, X) -> np.ndarray:
        """Mahalanobis distance (n, K) of each cycle to each class mean, in the shrunk covariance."""
        z = self.transform(X)
        d = z[:, None, :] - self.means[None]
        return np.sqrt(np.maximum(np.einsum("nki,ij,nkj->nk", d, self.precision, d), 0.0))

    def log_posterior(self, X) -> np.ndarray:
        """Per-cycle log-posteriors (n, K) with equal priors."""
        score = -0.5 * self.distances(X) ** 2
        return score - np.logaddexp.reduce(score, axis=1, keepdims=True)

    def take_scores(self, X) -> np.ndarray:
        """Mean log-posterior over a take's (or an output's) cycles, (K,)."""
        return self.log_posterior(X).mean(axis=0)

    def predict_take(self, X):
        return self.classes[int(np.argmax(self.take_scores(X)))]
