"""Online tracking: iSAM2 (or gtsam's IncrementalFixedLagSmoother) fed measurement by
measurement, with the same factors as the batch graph (:mod:`fusion.graph`).

:class:`Tracker` is the library object: a program calls :meth:`Tracker.add_frame` for
each camera frame (with its odometry motion, or after feeding speed / yaw-rate samples
through :meth:`Tracker.add_odometry`), :meth:`Tracker.add_gps` and
:meth:`Tracker.add_crossview` in any interleaving, :meth:`Tracker.update` when it wants
an answer, and :meth:`Tracker.estimate` for the current pose and covariance.

- The new-factor and new-value buffers are handed to iSAM2 once and cleared after every
  update (never the whole graph again).
- A cross-view result that arrives late (the network lags the camera) is attached to the
  frame whose time it carries; under a fixed lag, one older than the lag is counted and
  left out. Cross-view errors form the same exact AR(1) chain as in the batch graph: the
  newest row carries the chain-end weight (it holds the fresh part of the error), and
  when the next row arrives its unary factor is replaced by the interior weight (iSAM2
  factor removal; the removed factor's key is re-eliminated anyway by the new frame).
- A GPS fix waits until a frame at or after its time exists, then attaches to the nearest
  frame, shifted along the odometry. The bias chain is the batch's exact AR(1) chain of
  the fixes so far: the newest epoch's unary term carries the chain-end weight
  ``1/(1+phi)`` (1 for the first fix) at once, and when the next fix arrives it is
  replaced by the interior weight (factor removal, as for the cross-view chain). So
  every filtering answer is the batch answer of the data so far, and the first fix
  informs the track at once (a unary held back until the next fix would leave the first
  GPS period without any GPS information).
- Cross-view rows pass a gate first (``isam2.crossview_gate``): the Mahalanobis distance
  to the predicted pose once the track is established, agreement with a GPS fix before.
- Odometry scale calibration (``odometry.scale_calibration``, :class:`OnlineScale`): the
  scale estimated from the settled part of the track is applied to new odometry factors.
- Gauss-Markov odometry error (``odometry.error_model: gauss_markov``): each frame also
  gets the batch's unary term ``A(j)^-1 X(i) = V_i`` against the odometry dead-reckoned
  from the motions as put in the graph; like the GPS bias chain, the newest frame's term
  carries the chain-end weight at once and is replaced by the interior weight when the
  next frame arrives. A new alignment segment inserts ``A(j+1)`` and its link.

The chain weights of all three come from :mod:`fusion.ar1`. Feeding a recorded drive:
:class:`fusion.feed.MeasurementFeed` (odometry and GPS) and :mod:`fusion.replay`.
"""

from __future__ import annotations

import bisect
import time
from collections import deque

import gtsam
import numpy as np

from sequences.errors import ConfigError, SatfuseError
from sequences.frames import between, compose, rot2, wrap_angle

from . import ar1
from .calibration import OnlineScale
from .config import FusionConfig
from .factors import FREE_SIGMA_RAD, A, C, FactorFactory, G, GpsEpoch, X
from .graph import vo_phi, vo_unary_sigmas
from .inputs import (
    DropLog,
    inflate_vehicle_axes,
    interpolate_motion,
    odometry_covariance,
    odometry_from_rows,
)

#: Sigma (m) of the weak prior that keeps the first frame determinate before any absolute
#: measurement; wider ones make iSAM2's Cholesky factor too ill-conditioned to trust.
WEAK_PRIOR_SIGMA_M = 10.0
#: Sigma (m) of the weak prior's position between the first GPS fix and the
#: RELEASE_AFTER_FIXES-th (see ``_weak_prior``).
HELD_PRIOR_SIGMA_M = 30.0
#: GPS fixes after which the weak prior's position part goes altogether.
RELEASE_AFTER_FIXES = 3


#: ``isam2.factorization: auto``: the heading sigma (deg) of the newest frame from which on
#: iSAM2 eliminates by Cholesky (QR before). gtsam's Cholesky refuses a clique whose last
#: two diagonal entries are 2^12 apart, which a heading known to this much beside the
#: odometry's yaw sigma per frame reaches only below 2e-5 rad (visual odometry: 2.5e-4).
CHOLESKY_FROM_HEADING_SIGMA_DEG = 5.0


#: Frames kept before a fixed lag's window, and GPS epochs kept (the gate reads the last 3).
FORGET_MARGIN_FRAMES = 2
KEEP_GPS_EPOCHS = 3


class FrameHistory:
    """A list indexed by frame (or fix) number that forgets its oldest entries on request:
    under a fixed lag nothing reads a frame older than the window, so the tracker's memory
    stops growing once the window is full. ``len`` counts every entry ever appended; reading
    a forgotten one raises ``LookupError`` (a bug, not bad data)."""

    __slots__ = ("kept", "start")

    def __init__(self):
        self.kept: deque = deque()  # entries start .. len - 1
        self.start = 0  # index of the oldest entry kept

    def __len__(self) -> int:
        return self.start + len(self.kept)

    def append(self, item) -> None:
        self.kept.append(item)

    def __getitem__(self, i):
        n = len(self)
        if isinstance(i, slice):
            lo, hi, step = i.indices(n)
            if step != 1 or (lo < self.start and hi > lo):
                raise LookupError(
                    f"entries {lo}..{hi - 1} reach before the oldest kept ({self.start})"
                )
            return [self.kept[k - self.start] for k in range(lo, hi)]
        if i < 0:
            i += n
        if not self.start <= i < n:
            raise LookupError(f"entry {i} is not kept (kept: {self.start}..{n - 1})")
        return self.kept[i - self.start]

    def forget_before(self, i: int) -> None:
        """Drop the entries before index ``i``."""
        while self.start < i and self.kept:
            self.kept.popleft()
            self.start += 1


class Tracker:
    """Incremental smoother over camera frames; see the module docstring."""

    def __init__(
        self,
        cfg: FusionConfig,
        fixed_lag_s: float | None = None,
        output_lags_s: tuple[float, ...] | None = None,
        lag_covariance: bool = True,
    ):
        """``output_lags_s``: :meth:`take_lagged` reads out the estimate of every frame that
        has become this many seconds old (with its covariance unless ``lag_covariance`` is
        False); default ``isam2.output_lags_s``. A fixed-lag smoother's window must hold
        the longest."""
        self.cfg = cfg
        self.ff = FactorFactory(cfg)
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(cfg.isam2.relinearize_threshold)
        params.relinearizeSkip = cfg.isam2.relinearize_skip
        params.enablePartialRelinearizationCheck = cfg.isam2.partial_relinearization_check
        fact = cfg.isam2.factorization
        params.setFactorization("CHOLESKY" if fact == "cholesky" else "QR")
        self._qr_until_heading = fact == "auto"  # see CHOLESKY_FROM_HEADING_SIGMA_DEG
        self.fixed_lag_s = fixed_lag_s if fixed_lag_s is not None else cfg.isam2.fixed_lag_s
        if self.fixed_lag_s:
            # Marginalized and replaced factors leave empty slots in iSAM2's factor list,
            # which its re-solve path walks at every update: reuse them (one-hour drive at
            # a 10 s lag: 120,000 slots otherwise, step p99 7.6 -> 4.2 ms; same answers).
            params.findUnusedFactorSlots = True
            self._smoother = gtsam.IncrementalFixedLagSmoother(float(self.fixed_lag_s), params)
            self._isam = None
        else:
            self._isam = gtsam.ISAM2(params)
            self._smoother = None
        lags = cfg.isam2.output_lags_s if output_lags_s is None else output_lags_s
        if output_lags_s is None and self.fixed_lag_s:
            # The preset's lags, as far as the window holds them.
            lags = [x for x in lags if x <= self.fixed_lag_s]
        self.output_lags_s = tuple(sorted({float(x) for x in lags}))
        if any(x <= 0.0 for x in self.output_lags_s):
            raise ConfigError(f"output lags must be positive seconds, got {list(lags)}")
        if self.fixed_lag_s and self.output_lags_s and max(self.output_lags_s) > self.fixed_lag_s:
            raise ConfigError(
                f"an output lag of {max(self.output_lags_s):g} s does not fit in a fixed-lag "
                f"window of {self.fixed_lag_s:g} s: the frame would be marginalized by then"
            )
        self.lag_covariance = lag_covariance
        self._lag_next = dict.fromkeys(self.output_lags_s, 0)  # next frame due, per lag
        self.drops = DropLog()
        # Per frame: its time, the motion to the next frame as put in the graph (scaled) and
        # its body-frame covariance; under a fixed lag the frames before the window go.
        self.t_frames = FrameHistory()
        self.motions = FrameHistory()
        self.motion_covs = FrameHistory()
        self._t0: float | None = None
        self._new_graph = gtsam.NonlinearFactorGraph()
        self._new_values = gtsam.Values()
        self._new_stamps: dict[int, float] = {}
        self._latest: dict[int, np.ndarray] = {}  # cached estimates of recent frames
        self._pending_gps: list[tuple[float, np.ndarray, float]] = []
        self._odo_samples: list[tuple[float, float, float]] = []
        self._gps = FrameHistory()  # GpsEpoch per fix attached (the last few kept)
        self._gps_unary: dict | None = None  # the newest epoch's unary term (chain end)
        self._weak: dict | None = None  # the weak prior on the first frame
        self._cv_last: dict | None = None  # the newest cross-view row (AR(1) chain end)
        self._cv_prev_t: float | None = None  # time of the previous row received
        self._bias_last: dict | None = None  # the newest row's offset unary (chain end)
        self._bias_rows = 0  # rows given an offset variable C(k) so far
        self._remove: list[int] = []  # iSAM2 factor indices to remove at the next update
        self.last_cpu_ms = 0.0
        self.last_result = None  # gtsam.ISAM2Result of the latest update (for benchmarks)
        self._n_solved = 0  # frames handed to iSAM2 so far
        self._cov_cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._gate_rejects_run = 0
        self._startup_rows: deque = deque(
            maxlen=max(cfg.isam2.crossview_gate.startup_consensus_rows, 1)
        )
        self._heading_ok = False  # cross-view headings trusted (latched)
        self._position_only_rows_new = False  # start-up rows in the buffer
        self._heading_rows: deque = deque(
            maxlen=max(cfg.isam2.crossview_gate.heading_consensus_rows, 1)
        )
        cal = cfg.odometry.scale_calibration
        self.scale = OnlineScale(cal) if (cal.enabled and cal.online) else None
        # Gauss-Markov odometry chain: segment, its origin and the newest frame in the
        # odometry's own frame, distance since the segment began, the newest unary term.
        self._gm = cfg.odometry.error_model == "gauss_markov"
        self._vo: dict | None = None
        self._vo_last: dict | None = None

    # ------------------------------------------------------------------ frames and odometry
    @property
    def n_frames(self) -> int:
        return len(self.t_frames)

    def add_odometry(self, t_s: float, speed_mps: float, yaw_rate_radps: float) -> None:
        """Buffer a speed / yaw-rate sample; the next :meth:`add_frame` integrates them."""
        self._odo_samples.append((float(t_s), float(speed_mps), float(yaw_rate_radps)))

    def add_frame(
        self,
        t_s: float,
        motion: np.ndarray | None = None,
        cov: np.ndarray | None = None,
        initial: np.ndarray | None = None,
        measured: bool = True,
    ) -> int:
        """A new camera frame at ``t_s``; ``motion`` = ``T_prev_this`` (body frame) or None to
        integrate the buffered odometry samples. ``measured`` False: the motion bridges a
        gap without odometry (no scale calibration for it). ``initial`` (first frame only):
        the guess the weak prior is centred on. Returns the frame index."""
        t_s = float(t_s)
        i = self.n_frames
        if i and t_s <= self.t_frames[-1]:
            self.drops.add("frames", "frames not after the previous frame (skipped)")
            return i - 1
        if i == 0:
            self._t0 = t_s
            pose0 = np.zeros(3) if initial is None else np.asarray(initial, dtype=float)
            self._insert(X(0), pose0, t_s)
            # A weak prior keeps the first frame determinate before any absolute measurement.
            # It is a measurement too (10 m about a guess), so its position part widens when
            # the first GPS fix arrives and goes a few fixes later (``_weak_prior``).
            self._weak = {
                "pos": self._new_graph.size(),
                "index": None,
                "pose": pose0,
                "stage": "guess",
            }
            self._new_graph.add(self._weak_prior(pose0, "guess"))
            if self._gm:
                self._vo_node(0, t_s, pose0, None, True)
        else:
            if motion is None:
                motion, cov, measured = self._integrate(self.t_frames[-1], t_s)
            motion = np.asarray(motion, dtype=float)
            if cov is None:
                cov = odometry_covariance(motion[None], self.cfg.odometry)[0]
            if self.scale is not None:
                self.scale.add_motion(motion, measured)
                if measured:
                    motion, cov = self.scale.apply(motion, cov, self.cfg.odometry)
            self.motions.append(motion)
            self.motion_covs.append(np.asarray(cov, dtype=float))
            prev = self._pose_guess(i - 1)
            self._insert(X(i), compose(prev, motion), t_s)
            self._new_graph.add(self.ff.odometry(i - 1, motion, cov))
            if self._gm:
                self._vo_node(i, t_s, compose(prev, motion), motion, measured)
        self.t_frames.append(t_s)
        self._flush_gps(final=False)
        return i

    def _vo_node(
        self, i: int, t_s: float, guess: np.ndarray, motion: np.ndarray | None, measured: bool
    ) -> None:
        """Frame ``i``'s unary term of the Gauss-Markov odometry chain (see the module
        docstring); ``motion`` None for the first frame."""
        gm = self.cfg.odometry.gauss_markov
        vo = self._vo
        if motion is None:
            self._vo = vo = {"seg": 0, "origin": np.zeros(3), "V": np.zeros(3), "since": 0.0}
            self._insert(A(0), guess, t_s)
            phi_p = phi_y = None
        else:
            d = float(np.hypot(motion[0], motion[1]))
            vo["V"] = compose(vo["V"], motion)
            seg_m = gm.alignment_segment_m
            if not measured or (seg_m is not None and vo["since"] + d >= seg_m):
                j = vo["seg"]
                if measured:  # a bridge (no odometry) leaves the segments unlinked
                    self._new_graph.add(self.ff.alignment_link(j, between(vo["origin"], vo["V"])))
                vo.update(seg=j + 1, origin=vo["V"].copy(), since=0.0)
                self._insert(A(j + 1), guess, t_s)
            else:
                vo["since"] += d
            phi_p, phi_y = (0.0, 0.0) if not measured else map(float, vo_phi(np.array(d), gm))
            if self.fixed_lag_s:
                self._new_stamps[A(vo["seg"])] = t_s - (self._t0 or 0.0)  # keep it alive
        last = self._vo_last
        w_pos = w_yaw = 1.0
        if last is not None and phi_p is not None:
            # The previous frame is no longer the chain's end: its weights drop to the
            # interior value (replaced), the new end takes the end weight.
            last["w_pos"], w_pos = ar1.extend(last["w_pos"], phi_p)
            last["w_yaw"], w_yaw = ar1.extend(last["w_yaw"], phi_y)
            if self._frame_alive(last["frame"]):
                self._replace(last, self._vo_factor(last))
        entry = {
            "frame": i,
            "seg": vo["seg"],
            "V_local": between(vo["origin"], vo["V"]),
            "w_pos": w_pos,
            "w_yaw": w_yaw,
            "pos": self._new_graph.size(),
            "index": None,
        }
        self._new_graph.add(self._vo_factor(entry))
        self._vo_last = entry

    def _vo_factor(self, e: dict):
        sigma = vo_unary_sigmas(
            np.array([e["w_pos"]]), np.array([e["w_yaw"]]), self.cfg.odometry.gauss_markov
        )[0]
        return self.ff.vo_unary(e["frame"], e["seg"], e["V_local"], sigma)

    @staticmethod
    def _weak_prior(pose0: np.ndarray, stage: str):
        """The first frame's weak prior at ``stage``: ``guess`` (10 m about the first guess),
        ``held`` (from the first GPS fix: HELD_PRIOR_SIGMA_M, about 1 % of a fix of a few
        metres; it keeps iSAM2's system determinate while one fix and robust position-only
        rows are all the young track has: on KITTI 0027 with kitti_vo, x0 was
        "indeterminate" at frame 1 without it, though the batch Hessian is positive
        definite), ``released`` (from the RELEASE_AFTER_FIXES-th fix: yaw only, sigma pi,
        so the end-of-drive answer is the batch one)."""
        if stage == "released":
            return gtsam.PoseRotationPrior2D(
                X(0), gtsam.Rot2(float(pose0[2])), gtsam.noiseModel.Isotropic.Sigma(1, np.pi)
            )
        sigma_m = WEAK_PRIOR_SIGMA_M if stage == "guess" else HELD_PRIOR_SIGMA_M
        weak = gtsam.noiseModel.Diagonal.Sigmas(np.array([sigma_m] * 2 + [np.pi]))
        return gtsam.PriorFactorPose2(X(0), gtsam.Pose2(*map(float, pose0)), weak)

    def _replace(self, entry: dict, factor) -> None:
        """Swap a factor added earlier (``entry``: its buffer position, or its iSAM2 index
        once handed over) for ``factor``."""
        if entry["index"] is None:  # still in the buffer
            self._new_graph.replace(entry["pos"], factor)
        else:
            self._remove.append(int(entry["index"]))
            entry["pos"], entry["index"] = self._new_graph.size(), None
            self._new_graph.add(factor)

    def _integrate(self, t_a: float, t_b: float):
        s = np.asarray(self._odo_samples, dtype=float).reshape(-1, 3)
        drops = DropLog()
        if s.shape[0] < 2:
            dt = t_b - t_a
            c = self.cfg.odometry
            self.drops.add("odometry", "frame intervals without odometry (bridged)")
            last = self.motions[-1] if self.motions else np.zeros(3)
            return (
                last,
                np.diag(
                    [(c.bridge_sigma_mps * dt) ** 2] * 2 + [(c.bridge_sigma_yaw_radps * dt) ** 2]
                ),
                False,
            )
        T, cov, bridged = odometry_from_rows(
            np.array([t_a, t_b]), s[:, 0], s[:, 1], s[:, 2], self.cfg.odometry, drops
        )
        for (src, reason), n in drops.counts.items():
            if "outside" not in reason:
                self.drops.add(src, reason, n)
        # Keep the last sample at or before t_b: it brackets the next interval.
        keep = s[:, 0] >= t_b
        last_before = np.flatnonzero(s[:, 0] < t_b)
        idx = np.concatenate([last_before[-1:], np.flatnonzero(keep)])
        self._odo_samples = [tuple(r) for r in s[idx]]
        return T[0], cov[0], not bool(bridged[0])

    def _insert(self, key: int, pose: np.ndarray, t_s: float) -> None:
        self._new_values.insert(key, gtsam.Pose2(*map(float, pose)))
        self._new_stamps[key] = t_s - (self._t0 or 0.0)
        if gtsam.Symbol(key).chr() == ord("x"):
            self._latest[gtsam.Symbol(key).index()] = np.asarray(pose, dtype=float)

    def _pose_guess(self, i: int) -> np.ndarray:
        if i in self._latest:
            return self._latest[i]
        return self.estimate(i)[0]

    def _frame_alive(self, i: int) -> bool:
        """Whether frame ``i`` is still inside the fixed lag (a forgotten frame is not)."""
        return i >= self.t_frames.start and self._alive(self.t_frames[i])

    def _alive(self, t_s: float) -> bool:
        """Whether a variable of time ``t_s`` is still inside the fixed lag."""
        if not self.fixed_lag_s or not self.t_frames:
            return True
        return t_s >= self.t_frames[-1] - float(self.fixed_lag_s) + 1e-9

    # ------------------------------------------------------------------ GPS
    def add_gps(self, t_s: float, xy_enu: np.ndarray, sigma_h_m: float | None = None) -> None:
        """A GPS fix (ENU metres about the datum); sigma per axis, default from the config."""
        s = (
            self.cfg.gps.default_sigma_m
            if sigma_h_m is None or not np.isfinite(sigma_h_m)
            else sigma_h_m
        )
        self._pending_gps.append(
            (float(t_s), np.asarray(xy_enu, dtype=float), float(s) * self.cfg.gps.sigma_scale)
        )
        self._flush_gps(final=False)

    def _nearest_frame(self, t_s: float) -> int | None:
        """Index of the frame nearest ``t_s`` (bisection: no copy of the drive's times); None
        for a time before the frames kept (older than the fixed lag)."""
        tf = self.t_frames
        k = bisect.bisect_left(tf, t_s, lo=tf.start)
        if k == tf.start:
            if tf.start and t_s < tf[k]:
                return None
            return k
        if k == len(tf):
            return len(tf) - 1
        return k if tf[k] - t_s < t_s - tf[k - 1] else k - 1

    def _flush_gps(self, final: bool) -> None:
        if not self._pending_gps or not self.t_frames:
            return
        still = []
        for t, xy, s in sorted(self._pending_gps, key=lambda r: r[0]):
            if t > self.t_frames[-1] and not final:
                still.append((t, xy, s))
                continue
            self._attach_gps(t, xy, s)
        self._pending_gps = still

    def _attach_gps(self, t: float, xy: np.ndarray, sigma: float) -> None:
        g = self.cfg.gps
        tf = self.t_frames
        i = self._nearest_frame(t)
        if i is None:
            self.drops.add("gps", "fixes older than the fixed lag")
            return
        if abs(tf[i] - t) > g.attach_max_dt_s:
            self.drops.add("gps", f"fixes farther than {g.attach_max_dt_s:g} s from any frame")
            return
        if not self._alive(tf[i]):
            self.drops.add("gps", "fixes older than the fixed lag")
            return
        if self._gps and t <= self._gps[-1].t_s:
            self.drops.add("gps", "fixes not after the previous fix")
            return
        # The motions around frame i only (interpolate_motion looks one interval each way).
        lo, hi = max(i - 1, 0), min(i + 2, len(tf))
        odo = np.asarray(self.motions[lo : hi - 1]).reshape(-1, 3)
        delta = (
            interpolate_motion(odo, np.asarray(tf[lo:hi]), np.array([i - lo]), np.array([t]))[0]
            if hi - lo > 1
            else np.zeros(3)
        )
        yaw_i = float(self._pose_guess(i)[2])
        s_w, s_b = self.ff.split_sigma(np.array([sigma]))
        if not g.bias.enabled:
            self._new_graph.add(self.ff.gps_white(i, xy, float(sigma), delta, yaw_i))
            return
        k = len(self._gps)
        ep = GpsEpoch(k, i, t, xy, float(s_w[0]), float(s_b[0]), delta)
        p = self._pose_guess(i)[:2] + rot2(yaw_i) @ delta[:2]
        w = self._weak
        if w is not None and w["stage"] != "released" and self._frame_alive(0):
            stage = "held" if k + 1 < RELEASE_AFTER_FIXES else "released"
            if stage != w["stage"]:  # the fixes hold the position now
                w["stage"] = stage
                self._replace(w, self._weak_prior(w["pose"], stage))
        self._insert(G(k), np.array([p[0], p[1], 0.0]), tf[i])
        self._new_graph.add(self.ff.gps_link(ep, yaw_i))
        self._new_graph.add(self.ff.gps_pin(ep))
        w_first = 1.0
        if k > 0:
            prev = self._gps[-1]
            phi = float(ar1.phi(t - prev.t_s, g.bias.tau_s))
            sb = 0.5 * (prev.sigma_bias_m + ep.sigma_bias_m)
            linked = phi > ar1.PHI_NO_LINK and self._frame_alive(prev.frame)
            if linked:
                k_p = float(ar1.pair_sigma_mult(phi))
                self._new_graph.add(self.ff.gps_pair(prev, ep, sb * k_p))
                # The previous epoch is no longer the chain's end: its unary weight drops to
                # the interior value [1/(1+phi_{k-1}) or 1] - phi_k/(1+phi_k) (replaced).
                u = self._gps_unary
                if u is not None and u["ep"].k == prev.k:
                    self._replace_gps_unary(u, ar1.extend(u["w"], phi)[0])
                w_first = ar1.end_weight(phi)
        # The newest epoch is the chain's end: its unary term at the end weight, now.
        self._gps_unary = None
        if self._frame_alive(i):
            pos = self._new_graph.size()
            self._new_graph.add(self.ff.gps_unary(ep, ep.sigma_bias_m / np.sqrt(w_first)))
            self._gps_unary = {"ep": ep, "w": w_first, "pos": pos, "index": None}
        self._gps.append(ep)

    def _replace_gps_unary(self, u: dict, w: float) -> None:
        if not self._frame_alive(u["ep"].frame):
            return  # marginalized with its weight as it was
        self._replace(u, self.ff.gps_unary(u["ep"], u["ep"].sigma_bias_m / np.sqrt(w)))

    # ------------------------------------------------------------------ cross-view
    def add_crossview(self, t_s: float, pose_w: np.ndarray, cov_world: np.ndarray) -> bool:
        """A cross-view pose (world frame) of the frame at ``t_s``; late rows go to their frame."""
        c = self.cfg.crossview
        if not self.t_frames:
            self.drops.add("crossview", "rows before the first frame")
            return False
        tf = self.t_frames
        i = self._nearest_frame(float(t_s))
        if i is None:
            self.drops.add("crossview", "rows older than the fixed lag")
            return False
        if abs(tf[i] - t_s) > c.frame_match_max_dt_s:
            self.drops.add(
                "crossview", f"rows farther than {c.frame_match_max_dt_s:g} s from any frame"
            )
            return False
        if not self._alive(tf[i]):
            self.drops.add("crossview", "rows older than the fixed lag")
            return False
        cov = np.asarray(cov_world, dtype=float)
        if not (np.isfinite(cov).all() and np.linalg.eigvalsh(0.5 * (cov + cov.T)).min() > 0):
            self.drops.add("crossview", "rows with a covariance that is not positive definite")
            return False
        pose_w = np.asarray(pose_w, dtype=float)
        # The AR(1) weight uses the spacing of the rows as they arrive, gated or not (as the
        # batch uses the drive's spacing): a row after a rejected one is no fresher.
        # The very first row has no spacing yet: the frames' spacing, or at the first frame
        # the correlation time (weight 0.46 of its claim), rather than its full weight.
        tau = c.correlation_s_body()
        if self._cv_prev_t is not None:
            dt_rows = abs(float(t_s) - self._cv_prev_t)
        elif len(self.t_frames) > 1:
            dt_rows = self.t_frames[-1] - self.t_frames[-2]
        else:
            dt_rows = float(tau.max())
        self._cv_prev_t = float(t_s)
        # The gate tests one row against the prediction: a row's own spread is its fitted
        # claim (``cov``); the correlation inflation says how little a run of such rows adds
        # over one, and the prediction already carries it (with ``crossview_gate.inflate``
        # the established gate takes the inflated covariance instead: looser).
        infl = self.ff.crossview_inflation(dt_rows)
        gate_infl = infl if self.cfg.isam2.crossview_gate.inflate else np.ones(3)
        # With a cross-view offset, a single row spreads about the truth by its claim and
        # the offset together: that is what the gate and a start-up row go by.
        cov_one = self.ff.crossview_total_cov(pose_w, cov)
        cov_gate = inflate_vehicle_axes(cov_one, float(pose_w[2]), gate_infl)
        if self.cfg.isam2.crossview_gate.enabled and not self._gate(
            i, float(t_s), pose_w, cov_one, cov_gate
        ):
            return False
        if not self._heading_trusted(i, pose_w, cov_one):
            # Start-up: the row's position only, until the heading is established from
            # motion (or from agreeing rows without GPS): a row whose heading is far off
            # would otherwise turn the whole young track.
            self._new_graph.add(self.ff.crossview_position(i, pose_w, cov_one, np.sqrt(infl)))
            self._position_only_rows_new = True
            self.drops.add(
                "crossview", "rows taken for their position only (heading not yet established)"
            )
            return True
        last = self._cv_last
        w_new = np.ones(3)
        if c.bias.enabled:
            self._add_bias_row(i, float(t_s), pose_w, cov, infl)
            return True
        if c.error_model == "inflate":
            # Every row weighted by the interior AR(1) factor of each axis; nothing replaced.
            factor = self.ff.crossview(i, pose_w, cov, None, np.sqrt(infl))
            self._new_graph.add(factor)
            self._cv_last = {
                "frame": i,
                "t": float(t_s),
                "pose": pose_w,
                "cov": cov,
                "w_first": 1.0 / infl,
                "pos": -1,
                "index": -1,
            }
            return True
        if last is not None and t_s > last["t"] and i > last["frame"] and self._alive(last["t"]):
            phi = ar1.phi_per_axis(float(t_s) - last["t"], tau)
            if (phi > 0.0).any():
                # AR(1) chain per axis: the pair term, then the previous row's unary weight
                # drops to its interior value (replaced: removed from iSAM2 and added again).
                k_p = ar1.pair_sigma_mult(phi)
                self._new_graph.add(
                    self.ff.crossview_pair(
                        last["frame"], i, last["pose"], pose_w, last["cov"], cov, k_p
                    )
                )
                w_last, w_new = ar1.extend(last["w_first"], phi)
                self._replace_cv_unary(last, w_last)
        pos = self._new_graph.size()
        self._new_graph.add(self.ff.crossview(i, pose_w, cov, None, 1.0 / np.sqrt(w_new)))
        self._cv_last = {
            "frame": i,
            "t": float(t_s),
            "pose": pose_w,
            "cov": cov,
            "w_first": w_new,
            "pos": pos,
            "index": None,
        }
        return True

    def _add_bias_row(
        self, i: int, t_s: float, pose_w: np.ndarray, cov: np.ndarray, infl: np.ndarray
    ) -> None:
        """A row with its offset (``crossview.bias``; :func:`fusion.graph.build_graph`'s
        factors): ``C(k)`` stamped with the row's time, the link from its frame, the
        offset's pair term to the previous row and its unary term at the chain-end weight;
        the previous row's unary drops to its interior weight (replaced), as the GPS bias
        chain's, so each filtering answer is the batch answer of the rows so far."""
        b = self.cfg.crossview.bias
        sig = b.sigma_body()
        k = self._bias_rows
        self._bias_rows += 1
        self._insert(C(k), self._pose_guess(i), t_s)
        self._new_graph.add(self.ff.crossview_bias_link(i, k, pose_w, cov, None, np.sqrt(infl)))
        last = self._bias_last
        w_new = np.ones(3)
        if last is not None and last["k"] == k - 1 and t_s > last["t"] and self._alive(last["t"]):
            phi = ar1.phi_per_axis(t_s - last["t"], b.tau_s_body())
            if (phi > 0.0).any():
                self._new_graph.add(
                    self.ff.crossview_bias_pair(
                        k, last["pose"], pose_w, sig * ar1.pair_sigma_mult(phi)
                    )
                )
                w_last, w_new = ar1.extend(last["w"], phi)
                self._replace(last, self._bias_unary(last["k"], last["pose"], w_last))
        pos = self._new_graph.size()
        self._new_graph.add(self._bias_unary(k, pose_w, w_new))
        self._bias_last = {"k": k, "t": t_s, "pose": pose_w, "w": w_new, "pos": pos, "index": None}

    def _bias_unary(self, k: int, pose_w: np.ndarray, w: np.ndarray):
        sig = self.cfg.crossview.bias.sigma_body() / np.sqrt(np.maximum(w, 1e-12))
        return self.ff.crossview_bias_unary(k, pose_w, sig)

    def _heading_trusted(self, i: int, pose_w: np.ndarray, cov: np.ndarray) -> bool:
        """Whether cross-view headings go into the graph yet (latched once true): the
        track's own heading sigma, from GPS, odometry and the rows' positions, is within
        ``crossview_gate.heading_sigma_deg``; or, on a drive without GPS, the row's heading
        agrees with those of the ``heading_consensus_rows - 1`` rows before it (moved
        along the odometry). With the gate off, rows are trusted at once."""
        gate = self.cfg.isam2.crossview_gate
        if self._heading_ok or not gate.enabled:
            self._heading_ok = True
            return True
        sigma = self._solved_heading_sigma_deg()
        if sigma is not None and sigma <= gate.heading_sigma_deg:
            self._heading_ok = True
            return True
        if not self._any_gps():
            prev = list(self._heading_rows)
            self._heading_rows.append((i, pose_w.copy(), float(cov[2, 2])))
            need = gate.heading_consensus_rows - 1
            if need <= 0:
                self._heading_ok = True
                return True
            if len(prev) >= need:
                g_i = self._pose_guess(i)
                agree = True
                for j, z_j, v_j in prev[-need:]:
                    moved = compose(z_j, between(self._pose_guess(j), g_i))
                    r = float(wrap_angle(pose_w[2] - moved[2]))
                    agree &= r * r <= gate.startup_chi2_1dof * (v_j + float(cov[2, 2]))
                if agree:
                    self._heading_ok = True
                    return True
        return False

    # ------------------------------------------------------------------ gate
    def _predict(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """Predicted pose of frame ``i`` and its world-frame covariance from the current
        solution: the estimate where frame i is solved, else the newest solved frame moved
        along the buffered odometry (covariance added in the world frame)."""
        if i < self._n_solved:
            return self.estimate(i, covariance=True)
        k = self._n_solved - 1
        if k < 0:
            big = np.diag([WEAK_PRIOR_SIGMA_M**2] * 2 + [np.pi**2])
            return self._pose_guess(i), big
        pose, P = self.estimate(k, covariance=True)
        P = P.copy()
        for j in range(k, i):
            R = rot2(pose[2])
            Q = self.motion_covs[j]
            P[:2, :2] += R @ Q[:2, :2] @ R.T
            P[2, 2] += Q[2, 2]
            pose = compose(pose, self.motions[j])
        return pose, P

    def _gate(self, i: int, t_s: float, z: np.ndarray, C: np.ndarray, C_infl: np.ndarray) -> bool:
        """Whether a cross-view row of frame ``i`` goes into the graph (see
        :class:`fusion.config.CrossviewGateConfig`); rejections are counted."""
        gate = self.cfg.isam2.crossview_gate
        pred, P = self._predict(i)
        reason = None
        if np.sqrt(np.linalg.eigvalsh(P[:2, :2]).max()) <= gate.established_sigma_m:
            r = np.array([z[0] - pred[0], z[1] - pred[1], wrap_angle(z[2] - pred[2])])
            if float(r @ np.linalg.solve(P + C_infl, r)) > gate.chi2:
                reason = "rows rejected by the gate (Mahalanobis distance to the predicted pose)"
        else:
            fix = self._nearest_fix(t_s, gate.gps_agreement_max_dt_s)
            if fix is None:
                if self._any_gps() or t_s - (self._t0 or t_s) < gate.startup_gps_wait_s:
                    reason = "rows before the track is established and without a GPS fix near"
                elif not self._consensus(i, z, C):
                    reason = "rows at start-up without GPS that disagree with the rows before"
            else:
                t_fix, xy, sigma = fix
                # The fix moved to the row's frame along the track's own relative motion.
                j = self._nearest_frame(t_fix)
                j = i if j is None else j  # (a fix this near the row is never forgotten)
                shift = self._pose_guess(i)[:2] - self._pose_guess(j)[:2]
                r = z[:2] - (xy + shift)
                if (
                    float(r @ np.linalg.solve(C[:2, :2] + sigma**2 * np.eye(2), r))
                    > gate.startup_chi2
                ):
                    reason = "rows disagreeing with GPS at start-up"
        if reason is None:
            self._gate_rejects_run = 0
            return True
        self._gate_rejects_run += 1
        if self._gate_rejects_run > gate.reopen_after_rejects:
            self._gate_rejects_run = 0
            self.drops.add("crossview", "rows let through after a run of gate rejections")
            return True
        self.drops.add("crossview", reason)
        return False

    def _consensus(self, i: int, z: np.ndarray, C: np.ndarray) -> bool:
        """Start-up without GPS: whether the row agrees with each of the previous
        ``startup_consensus_rows - 1`` rows moved along the track's relative motion (failures
        land anywhere in the search range, so a run of them rarely agrees)."""
        gate = self.cfg.isam2.crossview_gate
        prev = list(self._startup_rows)
        self._startup_rows.append((i, z, C))
        if len(prev) < gate.startup_consensus_rows - 1:
            return False
        g_i = self._pose_guess(i)
        for j, z_j, C_j in prev[-(gate.startup_consensus_rows - 1) :]:
            moved = compose(z_j, between(self._pose_guess(j), g_i))
            r = z[:2] - moved[:2]
            if float(r @ np.linalg.solve(C[:2, :2] + C_j[:2, :2], r)) > gate.startup_chi2:
                return False
        return True

    def _any_gps(self) -> bool:
        return bool(self._gps or self._pending_gps)

    def _nearest_fix(self, t_s: float, max_dt: float):
        """(t, xy, total sigma) of the received fix nearest ``t_s`` within ``max_dt``."""
        fixes = [
            (e.t_s, e.xy, float(np.hypot(e.sigma_white_m, e.sigma_bias_m))) for e in self._gps[-3:]
        ]
        fixes += [(t, xy, s) for t, xy, s in self._pending_gps]
        if not fixes:
            return None
        best = min(fixes, key=lambda f: abs(f[0] - t_s))
        return best if abs(best[0] - t_s) <= max_dt else None

    def _replace_cv_unary(self, row: dict, w: np.ndarray) -> None:
        factor = self.ff.crossview(
            row["frame"], row["pose"], row["cov"], None, 1.0 / np.sqrt(np.maximum(w, 1e-12))
        )
        if row["index"] is None:  # still in the buffer
            self._new_graph.replace(row["pos"], factor)
        else:
            self._remove.append(int(row["index"]))
            self._new_graph.add(factor)

    # ------------------------------------------------------------------ solving
    def update(self, final: bool = False) -> float:
        """Hand the buffered factors to iSAM2 and clear the buffers; returns milliseconds."""
        if final:
            self._flush_gps(final=True)
        t0 = time.perf_counter()
        c0 = time.thread_time()
        try:
            if self._isam is not None:
                res = self._isam.update(self._new_graph, self._new_values, self._remove)
                if self._position_only_rows_new:
                    # Start-up: the heading is still loose, so the problem is strongly
                    # nonlinear; one more relinearization step converges it (a few frames).
                    self._isam.update()
            else:
                stamps = {int(k): float(v) for k, v in self._new_stamps.items()}
                self._smoother.update(self._new_graph, self._new_values, stamps, self._remove)
                res = self._smoother.getISAM2Result()
        except RuntimeError as exc:  # gtsam's IndeterminantLinearSystemException
            lines = [ln for ln in str(exc).splitlines() if ln.strip()]
            where = " ".join(lines[:2]) if lines else exc.__class__.__name__
            raise SatfuseError(
                f"iSAM2 cannot solve the graph at frame {self.n_frames - 1} ({where})"
            ) from None
        ms = 1e3 * (time.perf_counter() - t0)
        # CPU time of this thread (gtsam's wheel is single-threaded): the figure that does
        # not include waiting for a core on a shared machine.
        self.last_cpu_ms = 1e3 * (time.thread_time() - c0)
        self.last_result = res
        if (
            self._cv_last is not None
            and self._cv_last["index"] is None
            and self._cv_last["pos"] >= 0
        ):
            self._cv_last["index"] = int(res.getNewFactorsIndices()[self._cv_last["pos"]])
        for entry in (self._gps_unary, self._weak, self._vo_last, self._bias_last):
            if entry is not None and entry["index"] is None:
                entry["index"] = int(res.getNewFactorsIndices()[entry["pos"]])
        self._new_graph = gtsam.NonlinearFactorGraph()
        self._new_values = gtsam.Values()
        self._new_stamps = {}
        self._remove = []
        self._position_only_rows_new = False
        self._cov_cache = {}
        self._n_solved = self.n_frames
        if self.t_frames:
            n = self.n_frames
            self._latest = {i: self.estimate(i)[0] for i in range(max(0, n - 3), n)}
            self._settle_scale(n - 1)
            if self.fixed_lag_s:
                self._forget_before_window()
            if self._qr_until_heading:
                self._cholesky_once_heading_known()
        return ms

    @property
    def factorization(self) -> str:
        """How the next update eliminates: ``"qr"`` or ``"cholesky"``."""
        return str(self._solver().params().getFactorization()).lower()

    def _cholesky_once_heading_known(self) -> None:
        """``isam2.factorization: auto``: switch iSAM2's elimination from QR to Cholesky
        (gtsam reads it at every update) once the newest frame's heading is known to
        CHOLESKY_FROM_HEADING_SIGMA_DEG; latched."""
        if self._solved_heading_sigma_deg() <= CHOLESKY_FROM_HEADING_SIGMA_DEG:
            self._solver().params().setFactorization("CHOLESKY")
            self._qr_until_heading = False

    def _solved_heading_sigma_deg(self) -> float | None:
        """The heading sigma (deg) of the newest frame handed to iSAM2; None before any."""
        k = self._n_solved - 1
        if k < 0:
            return None
        _, P = self.estimate(k, covariance=True)
        return float(np.degrees(np.sqrt(max(P[2, 2], 0.0))))

    def _forget_before_window(self) -> None:
        """Under a fixed lag, forget the frames the window has left (their times, motions and
        covariances) and all but the newest GPS epochs: what is outside the window is never
        read again, so memory stops growing (``satfuse bench --long``)."""
        tf = self.t_frames
        first_alive = bisect.bisect_left(tf, tf[-1] - float(self.fixed_lag_s) + 1e-9, lo=tf.start)
        # Lag outputs not yet read, and a frame's neighbours (a GPS fix at the window's
        # first frame interpolates the motion before it; the row spacing reads two frames).
        keep = min([first_alive, *self._lag_next.values()]) - FORGET_MARGIN_FRAMES
        keep = min(keep, len(tf) - 2)
        if keep > tf.start:
            for h in (tf, self.motions, self.motion_covs):
                h.forget_before(keep)
        self._gps.forget_before(len(self._gps) - KEEP_GPS_EPOCHS)

    def take_lagged(self) -> list[tuple[float, int, np.ndarray, np.ndarray | None]]:
        """The fixed-lag estimates that became due since the last call: ``(lag_s, frame,
        pose (3,), world covariance (3, 3) or None)``, frame ``frame`` as known ``lag_s``
        seconds after its time (read at this call: the newest answer)."""
        out: list[tuple[float, int, np.ndarray, np.ndarray | None]] = []
        if not (self.t_frames and self._n_solved):
            return out
        t_new = self.t_frames[self._n_solved - 1]
        for lag in self.output_lags_s:
            j = self._lag_next[lag]
            while j < self._n_solved and self.t_frames[j] <= t_new - lag + 1e-9:
                pose, cov = self.estimate(j, covariance=self.lag_covariance)
                out.append((lag, j, pose, cov))
                j += 1
            self._lag_next[lag] = j
        return out

    def _settle_scale(self, newest: int) -> None:
        """Hand the scale calibration the estimate of the frame ``settle_frames`` back."""
        if self.scale is None:
            return
        j = newest - self.scale.cal.settle_frames
        if j < 0 or j % self.scale.cal.chord_frames or not self._frame_alive(j):
            return
        self.scale.settle(j, self.estimate(j)[0], newest)

    def _solver(self):
        return self._isam if self._isam is not None else self._smoother

    def estimate(
        self, i: int = -1, covariance: bool = False
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """Current pose of frame ``i`` (world) and, if asked, its 3x3 covariance in the world
        frame (x, y, yaw); ``i = -1`` is the latest frame."""
        i = self.n_frames - 1 if i < 0 else i
        if covariance and i in self._cov_cache:
            pose, cov = self._cov_cache[i]
            return pose.copy(), cov.copy()
        p = self._solver().calculateEstimatePose2(X(i))
        pose = np.array([p.x(), p.y(), p.theta()])
        cov = None
        if covariance:
            cb = np.asarray(self._solver().marginalCovariance(X(i)))
            R = np.eye(3)
            R[:2, :2] = rot2(pose[2])
            cov = R @ cb @ R.T
            self._cov_cache[i] = (pose.copy(), cov.copy())
        return pose, cov

    def trajectory(self) -> np.ndarray:
        """Estimates of all frames still held (all of them without a fixed lag)."""
        est = self._solver().calculateEstimate()
        out = np.full((self.n_frames, 3), np.nan)
        for i in range(self.n_frames):
            if est.exists(X(i)):
                p = est.atPose2(X(i))
                out[i] = (p.x(), p.y(), p.theta())
        return out


__all__ = ["FREE_SIGMA_RAD", "Tracker"]
