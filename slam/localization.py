"""Continuous localization (thesis sections 4.6 and 5.6): short-term maps registered on the
long-term map.

Sweeps are fused into a short-term map until it is mature (a number of in-range readings, not an
age: section 5.7). The pose generator proposes corrections around the believed pose; each is scored
by the absolute difference between the short-term map, moved by the correction, and the long-term
map over the cells both know. The correction (the candidates' score-weighted mean) is applied to
the pose from then on, and the short-term map is fused into the long-term map at the corrected
poses.

Where this differs from the thesis, and why:

- A correction whose overlap with the long-term map is below ``min_overlap`` cells is not a
  candidate, and without any candidate nothing is corrected. The thesis scores an empty overlap as a
  perfect match (score 0), so a short-term map over unknown ground can pull the pose anywhere.
- The score compares labels, not beliefs. The thesis's sum of absolute differences of beliefs
  (``score="sum"``) favours corrections that push the short-term map off the known map, because
  every cell that leaves the overlap lowers the sum; dividing by the overlap (``score="mean"``)
  fixes that, but is still dominated by how saturated the long-term map is under the short-term
  map (a young short-term map's free cells sit near 0.3, the long-term map's near 0), not by
  alignment. ``score="labels"`` (the default) is the mean absolute difference of the two maps'
  occupied/free labels over the cells the long-term map knows confidently: the share of cells
  on which they disagree.
- A correction must beat no correction fairly: a candidate whose overlap with the long-term map
  is below ``min_overlap_share`` of no correction's overlap is not considered (the mean score
  drops when disagreeing cells leave the overlap, with no better alignment), and with
  ``min_evidence`` the best must beat no correction by that many of the score's standard errors.
  On real logs, where a short-term map spans tens of metres of sparse readings, this is what
  keeps a perfect odometry perfect (docs/experiments.md).
- A short-term map is corrected only when a good share of it (``min_known_share``) lies on
  ground the long-term map knows: one mostly over new ground meets the map at its edge, where
  any correction fits about as well.
- The cell score picks which correction, the readings' echoes may veto it
  (``max_echo_contradiction``): a correction is refused when the short-term map's readings
  agree with the long-term map clearly better without it. A sonar map paints a reading's whole
  arc occupied while one point of it echoed, so at the true pose many of a short-term map's
  occupied cells lie on ground the long-term map knows free, and a rotation that moves them off
  it can win the cell score with no better alignment (room2 seed 11 from perfect odometry:
  2.5 deg, 195 mm). Per reading, the question is only whether some point of its arc meets an
  occupied cell, and whether the cone before the echo is clear.
- With an odometry model (``odometry_deg_per_m`` ...) no correction exceeds the error that the
  odometry can have gathered since the last accepted registration.
- The search space grows by one cell and one step of heading for every ``grow_every_mm`` travelled
  since the last accepted registration (the "ideal pose generator" of section 5.8): odometry error
  grows with distance, so a long short-term map, or one after skipped registrations, needs a wider
  search. ``grow_every_mm=None`` keeps the thesis's fixed search.
- Registration compares the short-term map with the long-term map *without the newest
  short-term maps* (``reference_delay``). Consecutive short-term maps overlap, so against the
  whole map a short-term map mostly meets the one just before it: registration then only chains
  short-term maps like scan matching, its errors add up, and the map turns with the robot (even
  from perfect odometry: docs/experiments.md). Against older evidence it corrects towards what
  was mapped before.
- The correction is the score-weighted mean of the candidates (``temperature``), not the best
  one alone: where several candidates match about equally well (a weak, ambiguous match, as in
  open areas or along a single wall) the pose moves little, and corrections finer than the
  pose generator's steps become possible.
- The odometry's systematic heading drift is learned from the heading corrections so far and
  applied between registrations (``drift_prior_mm``): a wheel-diameter mismatch turns every
  straight path at a steady rate per distance, which registration otherwise corrects only after
  the fact and in whole steps.
- A short-term map is closed early by a gap of ``max_gap_sweeps`` sweeps without an in-range
  reading, and registered only with at least ``min_readings`` readings: in the open centre of a
  room (section 5.7) a map would otherwise join readings from both sides of the gap.
- The short-term map is registered as a rigid set of cells rotated about the first pose of the
  short-term map (all candidates at once, as array operations), and fused into the long-term map by
  applying the sensor model again at the corrected poses instead of resampling a rotated grid.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from slam.grid import OccupancyGrid, check_positive
from slam.sensor_model import SonarModel

SCORES = ("labels", "mean", "sum")
"""Registration scores; see ``register``."""

CONFIDENT = 0.1
"""The ``labels`` score uses long-term cells whose belief is at least this far from 0.5."""


@dataclass(frozen=True)
class LocalizationConfig:
    """Parameters of continuous localization (thesis section 5.8).

    Attributes:
        maturity: in-range readings fused into a short-term map before it is registered. The
            thesis used 45; in our simulated rooms 45 readings are too few to register reliably
            (the localized ATE is worse than odometry's) and 180 works best (docs/experiments.md).
        search_cells: the pose generator's x and y range, +- cells (1).
        search_deg: the pose generator's heading range, +- degrees (3).
        step_deg: heading resolution of the pose generator (1 degree: with the defaults,
            3 x 3 x 7 = 63 poses).
        min_overlap: cells both maps must know for a correction to be considered.
        score: ``"labels"``, ``"mean"`` or the thesis's ``"sum"`` (see ``register``).
        grow_every_mm: widen the search by one cell and one step per this distance travelled since
            the last accepted registration (mm); None for the thesis's fixed search.
        max_search_cells / max_search_deg: the widest search growth may reach.
        min_readings: a short-term map closed early by a gap with fewer in-range readings (and
            fewer than ``maturity``) is fused without being registered: too little to register.
        max_gap_sweeps: close the short-term map early after this many sweeps in a row without
            an in-range reading (None: only maturity closes it). In an open area a short-term map
            would otherwise join readings from both sides of the gap with the heading error
            accumulated in between, and no rigid correction fits both.
        reference_delay: register against the long-term map without the last this many
            short-term maps. Consecutive short-term maps overlap; registered against the latest
            one, registration only chains them (scan matching) and the map turns with the robot
            (with perfect odometry room2 drifted to an ATE of 534 mm; with 3, 70 mm). 0 registers
            against the whole map (the thesis).
        temperature: the correction is the mean of the candidates weighted by
            ``exp(-(score - best) / temperature)`` (a posterior mean) rather than the best one
            alone: candidates within the score's noise of the best share the vote, so an
            ambiguous match moves the pose little, and corrections finer than a cell or a
            degree become possible. 0 takes the best candidate (the thesis).
        drift_prior_mm: learn the odometry's systematic heading drift (a wheel-diameter mismatch
            turns a straight path at a steady rate per distance): between registrations the
            heading is corrected by ``(sum of heading corrections) / (distance + drift_prior_mm)``
            per mm travelled. The prior distance keeps the rate near zero until enough
            corrections agree. None for no learning (the thesis).
        min_evidence: a correction is applied only if the best candidate's score beats the
            score of no correction by at least this many of the score's standard errors,
            ``sqrt(s0 (1 - s0) / n0)`` for the no-correction score ``s0`` (a share of
            disagreeing cells) over its ``n0`` overlapping cells; and then no correction is
            considered unless no correction itself has ``min_overlap`` cells. A match that
            is no better than its own noise (a short-term map along one wall, a sparse real
            log) leaves the pose alone. 0 (the default) applies the best candidate whenever
            it has enough overlap: measured, 2 made room2 from perfect odometry worse (205 mm
            instead of 138 mm), since there the harmful corrections are strong ones and the
            weak ones it skips are small fix-ups, and left the noisy rooms about where they
            were (docs/experiments.md). The cells are not independent samples (one reading
            paints its whole cone) and the best of ``k`` candidates beats no correction by
            chance by about ``sqrt(2 ln k)`` standard errors; counting readings instead of
            cells and asking for that chance level on top leaves room2 from perfect odometry
            at 0 mm on seeds 1-5, 11 and 12, but with default noise keeps only 6-11 of about
            90 corrections and the ratio rises from 0.08-0.48 (median 0.20) to 0.11-0.98
            (median 0.36): from perfect odometry the harmful corrections are the viewpoint
            bias of the sonar maps (on room2 seed 11, at the true pose 12-21 % of the overlap
            disagrees and shifts of up to 3 cells and 4 deg halve that), not noise, and no
            threshold on the score's noise separates them from the corrections drift needs.
        min_overlap_share: a candidate whose overlap with the long-term map is below this
            share of no correction's overlap is not considered: the label score is a mean
            over the overlap, so moving the short-term map partly off the known map drops
            disagreeing cells from it and lowers the score without any better alignment
            (on the Intel log from perfect odometry, the first accepted correction turned
            the map by 4 deg that way; with 0.9 the ATE there stays at 49 mm instead of
            1,236 mm, and the simulated rooms with default noise do as before). 0 considers
            every candidate.
        min_known_share: a correction is applied only if at least this share of the
            short-term map's cells lies on cells the long-term map knows confidently, as they
            lie with no correction: a short-term map mostly over new ground meets the known map
            at its edge, where a few dozen cells decide, and any correction fits about as well.
            On room2 from perfect odometry the first correction (5.8 deg, with 6 % of the
            short-term map on known ground) set off the drift the ATE of 134 mm came from;
            with 0.25 the rooms from perfect odometry end at 28-48 mm but for room2 seed 11
            (195 mm, where a strong first correction with 80 % on known ground is wrong: the
            echo check, ``max_echo_contradiction``, refuses that one), and the default-noise
            medians stay under 0.1 (docs/experiments.md). 0 registers any short-term map with
            ``min_overlap`` common cells.
        max_echo_contradiction: a correction the cell score picked is refused when the
            short-term map's readings miss the reference map more with it than with no
            correction by more than this many standard errors of the per-reading difference
            (``echo_misses``, ``echo_evidence``); refused, the pose stands as registered (the
            search stops growing). With 2 the default mapping (after the heading prior) from
            perfect odometry stays within 74 mm in room1 and room2 on seeds 1-3, 11 and 12
            (room2 seed 11: 74 mm instead of 195 mm; without the prior the same), the
            default-noise medians of ATE / odometry move by at most 0.012 and the real logs
            map as before (docs/experiments.md). Set on room2 seeds 1 and 11 and room1 seed 1;
            asking instead that the echoes favour the correction by 1 standard error kept
            perfect odometry within 63 mm but let ours without the prior drift (room2 seeds
            1-3 median 0.45 instead of 0.18). None applies every correction that passes the
            other guards (the thesis).
        echo_conflict_weight: the miss of a reading whose cone holds an occupied cell short of
            its echo (the sonar would have echoed there first), against 1 for an arc on known
            ground that meets no occupied cell.
        odometry_deg_per_m / odometry_deg_per_turn / odometry_mm_per_m: the odometry model's
            bound on the heading error (deg) it gathers per metre travelled and per full turn
            (360 deg turned), and on the position error (mm) per metre; the search, and so
            every correction, stays within that bound for the distance travelled and the
            angle turned since the last accepted registration (``slam.offline.ODOMETRY_BOUNDS``
            holds measured figures per simulated preset). None: no model, the search grows by
            ``grow_every_mm`` alone.
        enabled: False maps with odometry alone (the baseline of figure 5.4).
    """

    maturity: int = 180
    search_cells: int = 1
    search_deg: float = 3.0
    step_deg: float = 1.0
    min_overlap: int = 40
    score: str = "labels"
    grow_every_mm: float | None = 1500.0
    max_search_cells: int = 3
    max_search_deg: float = 6.0
    min_readings: int = 60
    max_gap_sweeps: int | None = 20
    reference_delay: int = 3
    temperature: float = 0.01
    drift_prior_mm: float | None = 5000.0
    min_evidence: float = 0.0
    min_overlap_share: float = 0.9
    min_known_share: float = 0.25
    max_echo_contradiction: float | None = 2.0
    echo_conflict_weight: float = 0.5
    odometry_deg_per_m: float | None = None
    odometry_deg_per_turn: float = 0.0
    odometry_mm_per_m: float | None = None
    enabled: bool = True

    def __post_init__(self) -> None:
        if not (isinstance(self.maturity, int) and self.maturity >= 1):
            raise ValueError(f"maturity must be an integer >= 1, got {self.maturity!r}")
        for name in ("search_cells", "max_search_cells", "min_overlap", "min_readings"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 0):
                raise ValueError(f"{name} must be an integer >= 0, got {value!r}")
        for name in ("search_deg", "max_search_deg"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a number >= 0, got {value!r}")
        check_positive(self.step_deg, "step_deg")
        if self.score not in SCORES:
            raise ValueError(f"score must be one of {SCORES}, got {self.score!r}")
        if self.grow_every_mm is not None:
            check_positive(self.grow_every_mm, "grow_every_mm")
        if not (isinstance(self.reference_delay, int) and self.reference_delay >= 0):
            raise ValueError(
                f"reference_delay must be an integer >= 0, got {self.reference_delay!r}"
            )
        if self.max_gap_sweeps is not None and not (
            isinstance(self.max_gap_sweeps, int) and self.max_gap_sweeps >= 1
        ):
            raise ValueError(
                f"max_gap_sweeps must be an integer >= 1 or None, got {self.max_gap_sweeps!r}"
            )
        if not (math.isfinite(self.temperature) and self.temperature >= 0):
            raise ValueError(f"temperature must be a number >= 0, got {self.temperature!r}")
        if self.drift_prior_mm is not None:
            check_positive(self.drift_prior_mm, "drift_prior_mm")
        for name in (
            "min_evidence",
            "min_overlap_share",
            "min_known_share",
            "max_echo_contradiction",
            "odometry_deg_per_m",
            "odometry_mm_per_m",
        ):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a number >= 0, got {value!r}")
        if not (0.0 <= self.echo_conflict_weight <= 1.0):
            raise ValueError(
                f"echo_conflict_weight must be in [0, 1], got {self.echo_conflict_weight!r}"
            )

    def search_space(
        self,
        travelled_mm: float,
        cell_mm: float = 35.0,
        turned_deg: float = 0.0,
        corrected: bool = False,
    ) -> tuple[int, float]:
        """``(cells, degrees)`` to search after travelling ``travelled_mm`` and turning
        ``turned_deg`` (in all, either way) unregistered, on cells of ``cell_mm``.

        With an odometry model the search is at most the odometry's error bound for that
        motion, plus, once a correction has been applied (``corrected``), the thesis's search
        (``search_cells``, ``search_deg``) for the error a registration itself may leave: the
        start pose is exact, so until then only odometry can have gone wrong.
        """
        if self.grow_every_mm is None:
            cells, degrees = self.search_cells, self.search_deg
        else:
            extra = int(travelled_mm // self.grow_every_mm)
            cells = max(self.search_cells, min(self.max_search_cells, self.search_cells + extra))
            degrees = max(
                self.search_deg, min(self.max_search_deg, self.search_deg + extra * self.step_deg)
            )
        metres = travelled_mm / 1000.0
        if self.odometry_deg_per_m is not None:
            bound = self.odometry_deg_per_m * metres + self.odometry_deg_per_turn * turned_deg / 360
            degrees = min(degrees, bound + (self.search_deg if corrected else 0.0))
        if self.odometry_mm_per_m is not None:
            bound_cells = math.floor(self.odometry_mm_per_m * metres / cell_mm)
            cells = min(cells, bound_cells + (self.search_cells if corrected else 0))
        return cells, degrees


THESIS = LocalizationConfig(
    maturity=45,
    score="sum",
    min_overlap=0,
    grow_every_mm=None,
    min_readings=0,
    max_gap_sweeps=None,
    reference_delay=0,
    temperature=0.0,
    drift_prior_mm=None,
    min_overlap_share=0.0,
    min_known_share=0.0,
    max_echo_contradiction=None,
)
"""The thesis's continuous localization (Appendix C's Matlab parameters: 45 in-range readings
per short-term map, +-1 cell x +-3 deg, the summed difference, an empty overlap as good as any);
with ``THESIS_HALF_ANGLE_DEG`` in the sensor model."""

THESIS_HALF_ANGLE_DEG = 7.0
"""The Matlab ``sonar_model``'s cone half-angle ``B`` (deg)."""


def candidate_poses(cells: int, degrees: float, step_deg: float) -> np.ndarray:
    """The pose generator: (k, 3) corrections ``(dx cells, dy cells, dth deg)``.

    Sorted by size, so that among equally good corrections the smallest (first) wins.
    """
    n_steps = math.floor(degrees / step_deg + 1e-9)
    dth = np.arange(-n_steps, n_steps + 1) * step_deg
    shifts = np.arange(-cells, cells + 1)
    grid = np.array(np.meshgrid(shifts, shifts, dth, indexing="ij")).reshape(3, -1).T
    size = np.abs(grid[:, 0]) + np.abs(grid[:, 1]) + np.abs(grid[:, 2]) / step_deg
    return grid[np.argsort(size, kind="stable")].astype(np.float64)


@dataclass
class Registration:
    """The outcome of registering one short-term map.

    Attributes:
        correction: ``(dx mm, dy mm, dth deg)`` applied, rotation about ``anchor``; zeros if none.
        anchor: ``(x, y)`` the rotation is about (mm): the short-term map's first pose.
        accepted: a candidate had enough overlap and evidence and was applied.
        overlap: cells both maps know at the best candidate.
        candidates: poses the generator proposed.
        readings: in-range readings in the short-term map.
        evidence: how many standard errors of the no-correction score the best candidate's
            score beats it by (0 when not scored; see ``LocalizationConfig.min_evidence``).
        known_share: the share of the short-term map's cells the long-term map knows
            confidently with no correction (0 when not scored; see
            ``LocalizationConfig.min_known_share``).
        echo_evidence: how many standard errors the correction's readings agree with the
            reference map better than with no correction (0 when not judged; see
            ``LocalizationConfig.max_echo_contradiction`` and ``echo_evidence``).
    """

    correction: np.ndarray
    anchor: np.ndarray
    accepted: bool
    overlap: int
    candidates: int
    readings: int
    evidence: float = 0.0
    known_share: float = 0.0
    echo_evidence: float = 0.0


def apply_correction(poses: np.ndarray, correction: np.ndarray, anchor: np.ndarray) -> np.ndarray:
    """Rotate (n, 3) poses by ``correction[2]`` degrees about ``anchor``, then shift them."""
    a = math.radians(correction[2])
    c, s = math.cos(a), math.sin(a)
    dx, dy = poses[:, 0] - anchor[0], poses[:, 1] - anchor[1]
    out = np.empty_like(poses)
    out[:, 0] = anchor[0] + c * dx - s * dy + correction[0]
    out[:, 1] = anchor[1] + s * dx + c * dy + correction[1]
    out[:, 2] = (poses[:, 2] + correction[2] + 180.0) % 360.0 - 180.0
    return out


def register(
    short_term: OccupancyGrid,
    long_term: OccupancyGrid,
    anchor: np.ndarray,
    candidates: np.ndarray,
    min_overlap: int,
    score: str = "labels",
) -> tuple[int, int, np.ndarray, np.ndarray]:
    """Score every candidate correction of a short-term map against the long-term map at once.

    Args:
        short_term: the short-term map (evidence only, prior 0.5).
        long_term: the long-term map.
        anchor: ``(x, y)`` the candidate rotations are about (mm).
        candidates: (k, 3) corrections ``(dx cells, dy cells, dth deg)``.
        min_overlap: fewest common cells a candidate needs.
        score: over the cells both maps know, ``"sum"`` is the thesis's
            ``sum |long - short|`` of beliefs, ``"mean"`` that sum divided by the overlap, and
            ``"labels"`` the mean of ``|label(long) - label(short)|`` (label 1 for a belief above
            0.5, else 0) over the cells whose long-term belief is at least ``CONFIDENT`` from 0.5.

    Returns:
        ``(best, overlap, scores, overlaps)``: the best candidate's index (-1 if none has enough
        overlap), its overlap in cells, every candidate's score (inf where the overlap is too
        small) and every candidate's overlap (cells).
    """
    rows, cols = np.nonzero(short_term.known())
    if not len(rows):
        nothing = np.zeros(len(candidates), dtype=np.int64)
        return -1, 0, np.full(len(candidates), np.inf), nothing
    c = short_term.cell_mm
    px = (cols + short_term.ix0 + 0.5) * c - anchor[0]
    py = (rows + short_term.iy0 + 0.5) * c - anchor[1]
    p_short = short_term.probabilities()[rows, cols]
    angles = np.unique(candidates[:, 2])
    rad = np.radians(angles)[:, None]
    # The cells the rotated cell centres fall in, for each distinct angle: (angles, cells).
    rot_ix = np.floor((anchor[0] + np.cos(rad) * px - np.sin(rad) * py) / c).astype(np.int64)
    rot_iy = np.floor((anchor[1] + np.sin(rad) * px + np.cos(rad) * py) / c).astype(np.int64)
    which = np.searchsorted(angles, candidates[:, 2])
    shift_x, shift_y = candidates[:, 0].astype(np.int64), candidates[:, 1].astype(np.int64)
    # Every cell a candidate can look at lies in one window of the long-term map: its beliefs
    # are computed once there, and each candidate gathers them by flat index.
    x0 = int(rot_ix.min() + shift_x.min())
    y0 = int(rot_iy.min() + shift_y.min())
    width = int(rot_ix.max() + shift_x.max()) + 1 - x0
    height = int(rot_iy.max() + shift_y.max()) + 1 - y0
    logodds = long_term.window(x0, y0, x0 + width, y0 + height)
    p_window = 1.0 / (1.0 + np.exp(-logodds))
    known_window = np.abs(logodds - long_term.prior_logodds) > 1e-9
    flat = (rot_iy - y0) * width + (rot_ix - x0)  # (angles, cells)
    index = flat[which] + (shift_y * width + shift_x)[:, None]  # (candidates, cells)
    if score == "labels":
        # 0: not confidently known, 1: confidently free, 3: confidently occupied.
        code = (known_window & (np.abs(p_window - 0.5) >= CONFIDENT)).astype(np.int8)
        code += 2 * (code & (p_window > 0.5))
        seen = code.ravel()[index]
        # A cell disagrees where the long-term label is the other one of the short-term's.
        other = np.where(p_short > 0.5, 1, 3).astype(np.int8)
        total = np.count_nonzero(seen == other, axis=1).astype(np.float64)
        overlap = np.count_nonzero(seen, axis=1)
    else:
        known = known_window.ravel()[index]
        p_long = p_window.ravel()[index]
        total = np.where(known, np.abs(p_long - p_short[None, :]), 0.0).sum(axis=1)
        overlap = known.sum(axis=1)
    scores = total if score == "sum" else total / np.maximum(overlap, 1)
    scores = np.where(overlap >= max(min_overlap, 1), scores, np.inf)
    best = int(np.argmin(scores))
    if not np.isfinite(scores[best]):
        return -1, 0, scores, overlap
    return best, int(overlap[best]), scores, overlap


def keep_overlap(scores: np.ndarray, overlaps: np.ndarray, share: float) -> np.ndarray:
    """``scores`` with inf for the candidates whose overlap is below ``share`` of no correction's
    (candidate 0's), when no correction has a finite score: a candidate that beats no correction
    by leaving the known map is no match."""
    if not (share and np.isfinite(scores[0])):
        return scores
    return np.where(overlaps >= share * overlaps[0], scores, np.inf)


def _evidence(scores: np.ndarray, overlaps: np.ndarray, min_overlap: int) -> float:
    """Standard errors of the no-correction score (candidate 0) by which the best score beats it.

    The score is a share of disagreeing cells, so its standard error over ``n0`` cells is
    ``sqrt(s0 (1 - s0) / n0)``; a no-correction score of exactly 0 cannot be beaten. 0 when no
    correction lacks ``min_overlap`` cells: without it there is nothing to compare against.
    """
    s0, n0 = float(scores[0]), int(overlaps[0])
    if not math.isfinite(s0) or n0 < max(min_overlap, 1):
        return 0.0
    gain = s0 - float(np.min(scores))
    if gain <= 0:
        return 0.0
    noise = math.sqrt(max(s0 * (1.0 - s0), 1e-12) / n0)
    return gain / noise


ARC_POINTS = 31
"""Points across a reading's cone, at its range, where ``echo_misses`` looks for its echo."""

CONE_RAYS = 7
"""Rays across a reading's cone along which ``echo_misses`` looks for occupied cells short of
its echo."""


def echo_misses(
    sensor: SonarModel,
    poses: np.ndarray,
    ranges: np.ndarray,
    reference: OccupancyGrid,
    anchor: np.ndarray,
    corrections: np.ndarray,
    conflict_weight: float,
) -> np.ndarray:
    """How badly each in-range reading disagrees with the reference map, per correction.

    A sonar reports the nearest echo anywhere in its cone, so a reading agrees with the map where
    some point of its arc (its range, across the cone) lies on a confidently occupied cell. It
    misses (1) where none does but some point of the arc lies on a confidently known cell, and
    conflicts (``conflict_weight``) where a confidently occupied cell lies inside the cone short
    of the echo, where the sonar would have echoed first; on unknown ground it scores 0. Unlike
    the cell score of ``register``, this does not count the arc's other cells, which a sonar
    map paints occupied across the whole cone while one point of it echoed.

    Args:
        sensor: the sonar model.
        poses: (n, 3) robot poses of the short-term map's sweeps (map frame, uncorrected).
        ranges: (n, k) their ranges (mm).
        reference: the map to judge against.
        anchor: ``(x, y)`` the corrections rotate about (mm).
        corrections: (m, 3) corrections ``(dx mm, dy mm, dth deg)``.
        conflict_weight: the miss of an occupied cell short of the echo.

    Returns:
        (m, readings) misses in [0, 1].
    """
    world = sensor.sonar_world_poses(poses)
    use = sensor.in_range(ranges)
    sx, sy, sth = world[use].T
    rho = ranges[use]
    cell = sensor.cell_mm
    across = np.radians(np.linspace(-sensor.half_angle_deg, sensor.half_angle_deg, ARC_POINTS))
    arc_angle = np.radians(sth)[:, None] + across
    arc_x = sx[:, None] + rho[:, None] * np.cos(arc_angle) - anchor[0]
    arc_y = sy[:, None] + rho[:, None] * np.sin(arc_angle) - anchor[1]
    # Inside the cone: rays across it, a point a cell apart up to the echo's occupied band.
    rays = np.radians(np.linspace(-sensor.half_angle_deg, sensor.half_angle_deg, CONE_RAYS))
    steps = np.arange(1, int(sensor.in_range_mm // cell) + 1) * cell
    short = steps[None, :] <= (rho - sensor.tolerance_mm - cell)[:, None]
    ray_angle = np.radians(sth)[:, None, None] + rays[None, :, None]
    cone_x = (sx[:, None, None] + steps * np.cos(ray_angle) - anchor[0]).reshape(len(rho), -1)
    cone_y = (sy[:, None, None] + steps * np.sin(ray_angle) - anchor[1]).reshape(len(rho), -1)
    inside = np.broadcast_to(short[:, None, :], (len(rho), CONE_RAYS, len(steps)))
    inside = inside.reshape(len(rho), -1)

    def lookup(x: np.ndarray, y: np.ndarray, dx: float, dy: float, dth: float) -> np.ndarray:
        """-1 confidently free, 1 confidently occupied, 0 otherwise, at corrected points."""
        c, s = math.cos(math.radians(dth)), math.sin(math.radians(dth))
        ix = np.floor((anchor[0] + c * x - s * y + dx) / cell).astype(np.int64)
        iy = np.floor((anchor[1] + s * x + c * y + dy) / cell).astype(np.int64)
        p, known = reference.lookup(ix, iy)
        confident = known & (np.abs(p - 0.5) >= CONFIDENT)
        return np.where(confident, np.where(p > 0.5, 1, -1), 0)

    misses = np.zeros((len(corrections), len(rho)))
    for i, (dx, dy, dth) in enumerate(corrections):
        arc = lookup(arc_x, arc_y, dx, dy, dth)
        missed = (arc != 0).any(axis=1) & ~(arc == 1).any(axis=1)
        conflict = (inside & (lookup(cone_x, cone_y, dx, dy, dth) == 1)).any(axis=1)
        misses[i] = np.minimum(missed + conflict_weight * conflict, 1.0)
    return misses


def echo_evidence(misses: np.ndarray) -> float:
    """Standard errors by which a correction's readings miss less than with no correction.

    Args:
        misses: (2, readings) from ``echo_misses``, no correction first.

    Returns:
        ``sum(d) / sqrt(sum(d**2))`` of the per-reading gains ``d`` (a paired test: readings
        that score the same either way do not count), 0 when no reading changes.
    """
    gain = misses[0] - misses[1]
    spread = math.sqrt(float((gain**2).sum()))
    return float(gain.sum()) / spread if spread else 0.0


def soft_correction(candidates: np.ndarray, scores: np.ndarray, temperature: float) -> np.ndarray:
    """The candidates' mean weighted by ``exp(-(score - best) / temperature)``.

    Args:
        candidates: (k, 3) corrections.
        scores: (k,) their scores, lower is better, inf for candidates not to consider (at
            least one finite).
        temperature: score difference that divides a candidate's weight by e; 0 returns the
            best candidate.
    """
    best = int(np.argmin(scores))
    if temperature == 0:
        return candidates[best].copy()
    ok = np.isfinite(scores)
    weights = np.exp(-(scores[ok] - scores[best]) / temperature)
    return (weights[:, None] * candidates[ok]).sum(axis=0) / weights.sum()


@dataclass
class ContinuousLocalizer:
    """Builds the long-term map from sweeps and corrects the odometry as it goes.

    Feed sweeps in order with ``add_sweep``; the estimate of the current pose is ``estimate(odom)``.
    The map frame is the frame of ``initial_correction`` applied to odometry (by default the
    odometry frame itself).

    Args:
        sensor: the sonar model (also fixes the cell size).
        config: localization parameters.
        initial_correction: ``(x mm, y mm, th deg)``: where odometry's origin lies in the map frame.
        grid: the long-term map to fill (a new growing grid by default).
    """

    sensor: SonarModel
    config: LocalizationConfig = field(default_factory=LocalizationConfig)
    initial_correction: tuple[float, float, float] = (0.0, 0.0, 0.0)
    grid: OccupancyGrid | None = None
    registrations: list[Registration] = field(default_factory=list)

    def __post_init__(self) -> None:
        if self.grid is None:
            self.grid = OccupancyGrid(self.sensor.cell_mm)
        elif self.grid.cell_mm != self.sensor.cell_mm:
            raise ValueError(
                f"grid cell_mm {self.grid.cell_mm} differs from the sensor model's "
                f"{self.sensor.cell_mm}"
            )
        self.long_term: OccupancyGrid = self.grid
        # The correction maps odometry to the map frame: rotation by `_rot` deg about the
        # odometry origin, then translation `_shift` (mm).
        x, y, th = (float(v) for v in self.initial_correction)
        self._rot = th
        self._shift = np.array([x, y])
        self._ranges: list[np.ndarray] = []
        self._readings = 0
        self._gap = 0  # sweeps in a row without an in-range reading
        self._last_odom: np.ndarray | None = None
        self._travelled = 0.0
        self._turned = 0.0  # deg turned either way since the last accepted registration
        self._corrected = False  # a non-zero correction has been applied
        self._distance = 0.0  # travelled in all (mm), for the drift rate
        self._heading_corrected = 0.0  # every heading correction applied (deg)
        self._poses: list[np.ndarray] = []  # map-frame poses of the pending sweeps
        # The map registration compares against: the long-term map without the newest
        # `reference_delay` short-term maps, whose evidence waits in `_recent`.
        self._reference = OccupancyGrid(self.sensor.cell_mm)
        self._reference.fuse_grid(self.long_term)
        self._recent: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
        self.fused_poses: list[np.ndarray] = []
        """Per sweep, the map-frame pose it was fused into the long-term map at."""

    # -- the correction -------------------------------------------------------------------------

    def estimate(self, odometry: np.ndarray) -> np.ndarray:
        """Map-frame poses (n, 3) for odometry poses (n, 3) with the current correction."""
        odometry = np.asarray(odometry, dtype=np.float64).reshape(-1, 3)
        return apply_correction(odometry, np.array([*self._shift, self._rot]), np.zeros(2))

    def _estimate_one(self, odometry: np.ndarray) -> np.ndarray:
        """``estimate`` of one odometry pose, in scalar arithmetic (a sweep at a time, where
        array operations on one row cost more than the sums): the same operations in the same
        order, so the same numbers."""
        a = math.radians(self._rot)
        c, s = math.cos(a), math.sin(a)
        x, y, th = (float(v) for v in odometry)
        # apply_correction with the anchor at the origin (0.0 + ... as it adds the anchor).
        return np.array(
            [
                0.0 + c * (x - 0.0) - s * (y - 0.0) + float(self._shift[0]),
                0.0 + s * (x - 0.0) + c * (y - 0.0) + float(self._shift[1]),
                (th + self._rot + 180.0) % 360.0 - 180.0,
            ]
        )

    def _compose(self, correction: np.ndarray, anchor: np.ndarray) -> None:
        """Follow the current correction by ``correction`` (rotation about ``anchor``); its
        heading counts in the learned drift (``drift_prior_mm``)."""
        a = math.radians(correction[2])
        rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
        self._shift = anchor + rot @ (self._shift - anchor) + correction[:2]
        self._rot = (self._rot + correction[2] + 180.0) % 360.0 - 180.0
        self._heading_corrected += correction[2]

    def turn(self, degrees: float, about: tuple[float, float]) -> None:
        """Turn the estimate by ``degrees`` about the map point ``about`` (mm), from a heading
        measured apart from registration (``slam.rectilinear.AxisCompass``); the turn counts
        with the registrations' heading corrections in the learned drift
        (``drift_prior_mm``)."""
        self._compose(np.array([0.0, 0.0, float(degrees)]), np.asarray(about, dtype=np.float64))

    @property
    def drift_deg_per_mm(self) -> float:
        """The learned heading drift of the odometry (deg per mm; 0 without learning)."""
        if self.config.drift_prior_mm is None or not self.config.enabled:
            return 0.0
        return self._heading_corrected / (self._distance + self.config.drift_prior_mm)

    # -- sweeps ---------------------------------------------------------------------------------

    @property
    def pending_sweeps(self) -> int:
        """Sweeps waiting in the current short-term map."""
        return len(self._poses)

    def add_sweep(self, odometry: np.ndarray, ranges: np.ndarray) -> Registration | None:
        """Add one sweep; register and fuse the short-term map once it is mature (or a gap ends it).

        Args:
            odometry: the odometry pose ``(x mm, y mm, th deg)`` of the sweep.
            ranges: one range per transducer (mm).

        Returns:
            The registration, when this sweep closed the short-term map.
        """
        odometry = np.asarray(odometry, dtype=np.float64)
        ranges = np.asarray(ranges, dtype=np.float64)
        if self._last_odom is not None:
            step = math.hypot(*(odometry[:2] - self._last_odom[:2]))
            self._travelled += step
            self._turned += abs((odometry[2] - self._last_odom[2] + 180.0) % 360.0 - 180.0)
            turn = self.drift_deg_per_mm * step
            if turn:
                # The learned drift, turning about where the robot is now.
                self._compose(np.array([0.0, 0.0, turn]), self._estimate_one(odometry)[:2])
            self._distance += step
        self._last_odom = odometry
        self._poses.append(self._estimate_one(odometry))
        self._ranges.append(ranges)
        new = int(np.count_nonzero(self.sensor.in_range(ranges)))
        self._readings += new
        self._gap = 0 if new else self._gap + 1
        if self._readings >= self.config.maturity:
            return self.flush()
        gap = self.config.max_gap_sweeps
        if gap is not None and self._gap >= gap and self._readings:
            return self.flush()
        return None

    def flush(self) -> Registration | None:
        """Register and fuse the current short-term map now, mature or not."""
        if not self._poses:
            return None
        ranges = np.array(self._ranges)
        readings = self._readings
        poses = np.array(self._poses)
        self._ranges, self._readings, self._poses = [], 0, []
        anchor = poses[0, :2].copy()
        correction = np.zeros(3)
        accepted, overlap, n_candidates, strength, known_share = False, 0, 0, 0.0, 0.0
        echo = 0.0
        uncorrected: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        # A mature map is always registered; `min_readings` holds back maps a gap closed.
        least = max(min(self.config.min_readings, self.config.maturity), 1)
        if self.config.enabled and readings >= least:
            short_term = OccupancyGrid(self.sensor.cell_mm)
            uncorrected = self.sensor.evidence(poses, ranges)
            short_term.fuse(*uncorrected)
            cells, degrees = self.config.search_space(
                self._travelled, self.sensor.cell_mm, self._turned, self._corrected
            )
            candidates = candidate_poses(cells, degrees, self.config.step_deg)
            n_candidates = len(candidates)
            reference = self._reference if self.config.reference_delay else self.long_term
            best, overlap, scores, overlaps = register(
                short_term,
                reference,
                anchor,
                candidates,
                self.config.min_overlap,
                self.config.score,
            )
            if best >= 0:
                scores = keep_overlap(scores, overlaps, self.config.min_overlap_share)
                best = int(np.argmin(scores))
                overlap = int(overlaps[best])
            strength = _evidence(scores, overlaps, self.config.min_overlap)
            known_share = float(overlaps[0]) / max(short_term.known_count(), 1)
            if (
                best >= 0
                and strength >= self.config.min_evidence
                and known_share >= self.config.min_known_share
            ):
                chosen = soft_correction(candidates, scores, self.config.temperature)
                proposal = chosen * np.array([self.sensor.cell_mm] * 2 + [1.0])
                accepted = True
                veto = self.config.max_echo_contradiction
                if veto is not None and np.any(proposal):
                    misses = echo_misses(
                        self.sensor,
                        poses,
                        ranges,
                        reference,
                        anchor,
                        np.array([np.zeros(3), proposal]),
                        self.config.echo_conflict_weight,
                    )
                    echo = echo_evidence(misses)
                    accepted = echo >= -veto
                    if not accepted:
                        # No correction explains the echoes better: the pose stands, as
                        # good as registered, and the search stops growing.
                        self._travelled = self._turned = 0.0
            if accepted:
                correction = proposal
                self._compose(correction, anchor)
                poses = apply_correction(poses, correction, anchor)
                self._travelled = self._turned = 0.0
                self._corrected = self._corrected or bool(np.any(correction))
        # Not corrected, the sweeps are fused where the short-term map has them already.
        if uncorrected is None or accepted:
            evidence = self.sensor.evidence(poses, ranges)
        else:
            evidence = uncorrected
        self.long_term.fuse(*evidence)
        if self.config.reference_delay:
            self._recent.append(evidence)
            if len(self._recent) > self.config.reference_delay:
                self._reference.fuse(*self._recent.pop(0))
        self.fused_poses.extend(poses)
        result = Registration(
            correction,
            anchor,
            accepted,
            overlap,
            n_candidates,
            readings,
            strength,
            known_share,
            echo,
        )
        self.registrations.append(result)
        return result
