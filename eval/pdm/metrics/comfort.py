"""Comfort: history comfort (HC), PDMS v1 comfort (C) and two-frame extended comfort (EC).

Six bounds on Savitzky-Golay filtered signals exactly as NavSim's ``pdm_comfort_metrics`` calls scipy: centre
longitudinal / lateral acceleration (window min(8, n), order 2), jerk magnitude and longitudinal jerk (window
min(15, n), order 2, first derivative of the rounded acceleration), yaw rate (window 5, order 2) and yaw
acceleration (window 5, order 3); every signal rounded to 8 decimals; bounds strict. HC pads the states with
the human past (NavSim's 14 states at t = -1.5 ... -0.2 s) on a uniform 0.1 s axis.
"""

from __future__ import annotations

import functools

import numpy as np
from scipy.signal import savgol_filter

from eval.pdm.config import DEFAULT_CONFIG, ScorerConfig
from eval.pdm.geometry import BoolArray
from eval.pdm.inputs import FloatArray, IntArray, StateIndex

#: Columns of ``comfort_within_bounds``: lon accel, lat accel, jerk, lon jerk, yaw accel, yaw rate (NavSim order).
COMFORT_BOUND_NAMES: tuple[str, ...] = ("lon_accel", "lat_accel", "jerk", "lon_jerk", "yaw_accel", "yaw_rate")


def time_axis_s(num_frames: int, interval_s: float) -> FloatArray:
    """NavSim's comfort time axis ``arange(n) * interval`` [s]."""
    return np.arange(0, num_frames).astype(np.float64) * interval_s


def _mean_step(time_s: FloatArray) -> float:
    dx = np.diff(time_s, axis=-1)
    if not (dx > 0).all():
        raise ValueError("comfort time axis must be strictly increasing")
    return float(dx.mean())


def phase_unwrap(headings: FloatArray) -> FloatArray:
    """NavSim ``_phase_unwrap``: successive differences brought into [-pi, pi] along the last axis."""
    two_pi = 2.0 * np.pi
    adjustments = np.zeros_like(headings)
    adjustments[..., 1:] = np.cumsum(np.round(np.diff(headings, axis=-1) / two_pi), axis=-1)
    return headings - two_pi * adjustments


def filtered_acceleration(signal: FloatArray, config: ScorerConfig) -> FloatArray:
    """NavSim ``_extract_ego_acceleration`` filter + rounding of ``[P, n]``."""
    n = signal.shape[-1]
    out = savgol_filter(
        signal, polyorder=config.accel_poly_order, window_length=min(config.accel_window, n), axis=-1
    )
    return np.round(out, decimals=config.comfort_decimals)


def derivative(
    signal: FloatArray, time_s: FloatArray, window: int, poly_order: int, deriv_order: int
) -> FloatArray:
    """NavSim ``_approximate_derivatives`` of ``[P, n]`` (window clipped to n)."""
    window = min(window, time_s.shape[0])
    if not poly_order < window:
        raise ValueError(f"{poly_order} < {window} does not hold")
    return savgol_filter(
        signal,
        polyorder=poly_order,
        window_length=window,
        deriv=deriv_order,
        delta=_mean_step(time_s),
        axis=-1,
    )


def comfort_signals(
    states: FloatArray, time_s: FloatArray, rear_axle_to_center_m: float, config: ScorerConfig
) -> dict[str, FloatArray]:
    """The six filtered, rounded comfort signals of ``states [P, n, 11]`` -> name -> ``[P, n]``."""
    d = rear_axle_to_center_m
    w = states[..., StateIndex.ANGULAR_VELOCITY]
    alpha = states[..., StateIndex.ANGULAR_ACCELERATION]
    lon_center = (
        states[..., StateIndex.ACCELERATION_X] + d * w**2
    ) + d * alpha  # nuPlan get_acceleration_shifted
    lat_center = (states[..., StateIndex.ACCELERATION_Y] + 0.0 * w**2) + 0.0 * alpha
    magnitude = np.hypot(states[..., StateIndex.ACCELERATION_X], states[..., StateIndex.ACCELERATION_Y])
    dec = config.comfort_decimals
    lon = filtered_acceleration(lon_center, config)
    lat = filtered_acceleration(lat_center, config)
    mag = filtered_acceleration(magnitude, config)
    n = states.shape[1]
    jw = min(config.jerk_window, n)
    jerk = np.round(derivative(mag, time_s, jw, config.jerk_poly_order, 1), decimals=dec)
    lon_jerk = np.round(derivative(lon, time_s, jw, config.jerk_poly_order, 1), decimals=dec)
    heading = phase_unwrap(states[..., StateIndex.HEADING])
    yaw_rate = np.round(
        derivative(heading, time_s, config.yaw_window, config.yaw_rate_poly_order, 1), decimals=dec
    )
    yaw_accel = np.round(
        derivative(heading, time_s, config.yaw_window, config.yaw_accel_poly_order, 2), decimals=dec
    )
    return {
        "lon_accel": lon,
        "lat_accel": lat,
        "jerk": jerk,
        "lon_jerk": lon_jerk,
        "yaw_accel": yaw_accel,
        "yaw_rate": yaw_rate,
    }


def _within(values: FloatArray, lo: float, hi: float) -> BoolArray:
    return np.all((values > lo) & (values < hi), axis=-1)


def comfort_within_bounds(
    states: FloatArray, time_s: FloatArray, rear_axle_to_center_m: float, config: ScorerConfig
) -> BoolArray:
    """NavSim ``ego_is_comfortable``: ``[P, n, 11]`` -> ``[P, 6]`` bool (COMFORT_BOUND_NAMES order)."""
    s = comfort_signals(states, time_s, rear_axle_to_center_m, config)
    return np.stack(
        [
            _within(s["lon_accel"], config.min_lon_accel_mps2, config.max_lon_accel_mps2),
            _within(s["lat_accel"], -config.max_abs_lat_accel_mps2, config.max_abs_lat_accel_mps2),
            _within(s["jerk"], -config.max_abs_jerk_mps3, config.max_abs_jerk_mps3),
            _within(s["lon_jerk"], -config.max_abs_lon_jerk_mps3, config.max_abs_lon_jerk_mps3),
            _within(s["yaw_accel"], -config.max_abs_yaw_accel_rad_s2, config.max_abs_yaw_accel_rad_s2),
            _within(s["yaw_rate"], -config.max_abs_yaw_rate_rad_s, config.max_abs_yaw_rate_rad_s),
        ],
        axis=-1,
    )


@functools.lru_cache(maxsize=512)
def _filter_matrix(n: int, window: int, poly_order: int, deriv_order: int, delta: float) -> FloatArray:
    """scipy's ``savgol_filter`` (mode 'interp') on length ``n`` as a matrix ``F [n, n]``: filtered = F @ signal."""
    out = savgol_filter(
        np.eye(n), window_length=window, polyorder=poly_order, deriv=deriv_order, delta=delta, axis=0
    )
    out.setflags(write=False)
    return out


@functools.lru_cache(maxsize=256)
def _prefix_filters(
    lengths: tuple[int, ...], total: int, window: int, poly_order: int, deriv_order: int, interval_s: float
) -> FloatArray:
    """Rows ``[sum(lengths), total]``: the filter of every prefix ``signal[:n]`` stacked (one matmul for all)."""
    rows = []
    for n in lengths:
        w = min(window, n)
        if not poly_order < w:
            raise ValueError(f"{poly_order} < {w} does not hold")
        delta = _mean_step(time_axis_s(n, interval_s)) if deriv_order else 1.0
        block = np.zeros((n, total))
        block[:, :n] = _filter_matrix(n, w, poly_order, deriv_order, delta)
        rows.append(block)
    out = np.concatenate(rows, axis=0)
    out.setflags(write=False)
    return out


def _segment_derivatives(
    stacked: FloatArray,
    lengths: tuple[int, ...],
    window: int,
    poly_order: int,
    deriv_order: int,
    interval_s: float,
) -> FloatArray:
    """Filter each stacked segment ``[..., S]`` on its own (second-stage derivative of the rounded signals)."""
    out = np.empty_like(stacked)
    start = 0
    for n in lengths:
        w = min(window, n)
        if not poly_order < w:
            raise ValueError(f"{poly_order} < {w} does not hold")
        f = _filter_matrix(n, w, poly_order, deriv_order, _mean_step(time_axis_s(n, interval_s)))
        out[..., start : start + n] = stacked[..., start : start + n] @ f.T
        start += n
    return out


#: State columns the comfort bounds read, in ``comfort_columns`` order.
COMFORT_COLUMNS: tuple[int, ...] = (
    StateIndex.ACCELERATION_X,
    StateIndex.ACCELERATION_Y,
    StateIndex.ANGULAR_VELOCITY,
    StateIndex.ANGULAR_ACCELERATION,
    StateIndex.HEADING,
)


def comfort_columns(states: FloatArray) -> FloatArray:
    """``states [..., S, 11]`` -> the columns the bounds read, contiguous ``[5, ..., S]`` (COMFORT_COLUMNS order)."""
    return np.ascontiguousarray(np.moveaxis(states[..., list(COMFORT_COLUMNS)], -1, 0))


def comfort_bounds_of_prefixes(
    states: FloatArray | None,
    lengths: tuple[int, ...],
    rear_axle_to_center_m: float,
    config: ScorerConfig,
    columns: FloatArray | None = None,
) -> BoolArray:
    """``ego_is_comfortable`` of every prefix ``states[:, :n]`` at once -> ``[P, len(lengths), 6]`` bool.

    The Savitzky-Golay filters are linear, so each prefix's scipy filter is applied as a cached matrix (equal to
    scipy's output to ~1e-15 before NavSim's rounding to 8 decimals). ``columns``: ``comfort_columns(states)``
    when already gathered (``states`` may then be None).
    """
    ax, ay, w, alpha, heading_raw = comfort_columns(states) if columns is None else columns
    total = ax.shape[-1]
    d = rear_axle_to_center_m
    lon_center = (ax + d * w**2) + d * alpha
    lat_center = (ay + 0.0 * w**2) + 0.0 * alpha
    magnitude = np.hypot(ax, ay)
    heading = phase_unwrap(heading_raw)
    dec, dt = config.comfort_decimals, config.interval_s
    acc_f = _prefix_filters(lengths, total, config.accel_window, config.accel_poly_order, 0, dt)
    acc = np.round(np.stack([lon_center, lat_center, magnitude]) @ acc_f.T, decimals=dec)  # [3, P, S]
    jerks = np.round(
        _segment_derivatives(acc[[2, 0]], lengths, config.jerk_window, config.jerk_poly_order, 1, dt),
        decimals=dec,
    )  # magnitude jerk, lon jerk
    yaw_rate = np.round(
        heading @ _prefix_filters(lengths, total, config.yaw_window, config.yaw_rate_poly_order, 1, dt).T,
        decimals=dec,
    )
    yaw_acc = np.round(
        heading @ _prefix_filters(lengths, total, config.yaw_window, config.yaw_accel_poly_order, 2, dt).T,
        decimals=dec,
    )
    ok = np.stack(
        [
            (acc[0] > config.min_lon_accel_mps2) & (acc[0] < config.max_lon_accel_mps2),
            (acc[1] > -config.max_abs_lat_accel_mps2) & (acc[1] < config.max_abs_lat_accel_mps2),
            (jerks[0] > -config.max_abs_jerk_mps3) & (jerks[0] < config.max_abs_jerk_mps3),
            (jerks[1] > -config.max_abs_lon_jerk_mps3) & (jerks[1] < config.max_abs_lon_jerk_mps3),
            (yaw_acc > -config.max_abs_yaw_accel_rad_s2) & (yaw_acc < config.max_abs_yaw_accel_rad_s2),
            (yaw_rate > -config.max_abs_yaw_rate_rad_s) & (yaw_rate < config.max_abs_yaw_rate_rad_s),
        ],
        axis=-1,
    )  # [P, S, 6]
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
    return np.logical_and.reduceat(ok, starts, axis=1)


def history_comfort(
    states: FloatArray,
    history: FloatArray | None,
    horizon_frames: IntArray,
    rear_axle_to_center_m: float,
    config: ScorerConfig,
) -> tuple[FloatArray, BoolArray]:
    """HC ``[P, H]`` and the bounds ``[P, H, 6]``: states ``[P, T, 11]`` up to ``N_h`` after the history padding.

    Without a history (NavSim: ``human_past_trajectory is None``) HC is 1.
    """
    num_p = states.shape[0]
    h = horizon_frames.shape[0]
    if history is None:
        return np.ones((num_p, h)), np.ones((num_p, h, len(COMFORT_BOUND_NAMES)), dtype=bool)
    last = int(horizon_frames.max()) + 1
    # Only the columns the bounds read are padded: [5, P, Hh + last].
    past = comfort_columns(history)[:, None, :]
    padded = np.concatenate(
        [np.broadcast_to(past, (past.shape[0], num_p, past.shape[2])), comfort_columns(states[:, :last])], axis=-1
    )
    lengths = tuple(int(history.shape[0] + n + 1) for n in horizon_frames)
    bounds = comfort_bounds_of_prefixes(None, lengths, rear_axle_to_center_m, config, columns=padded)
    return bounds.all(axis=-1).astype(np.float64), bounds


def v1_comfort(
    states: FloatArray, horizon_frames: IntArray, rear_axle_to_center_m: float, config: ScorerConfig
) -> FloatArray:
    """NavSim v1.1 comfort C ``[P, H]``: the six bounds on the simulated states 0 ... N alone."""
    last = int(horizon_frames.max()) + 1
    lengths = tuple(int(n + 1) for n in horizon_frames)
    bounds = comfort_bounds_of_prefixes(states[:, :last], lengths, rear_axle_to_center_m, config)
    return bounds.all(axis=-1).astype(np.float64)


def _rms(values: FloatArray) -> FloatArray:
    return np.sqrt(np.mean(values**2, axis=1))


def extended_comfort_features(
    states: FloatArray, time_s: FloatArray, config: ScorerConfig
) -> dict[str, FloatArray]:
    """NavSim ``extract_features``: acceleration magnitude, jerk, yaw rate, yaw acceleration (order 2) ``[B, n]``."""
    dec = config.comfort_decimals
    mag = filtered_acceleration(
        np.hypot(states[..., StateIndex.ACCELERATION_X], states[..., StateIndex.ACCELERATION_Y]), config
    )
    jw = min(config.jerk_window, states.shape[1])
    heading = phase_unwrap(states[..., StateIndex.HEADING])
    return {
        "acceleration": mag,
        "jerk": np.round(derivative(mag, time_s, jw, config.jerk_poly_order, 1), decimals=dec),
        "yaw_rate": np.round(
            derivative(heading, time_s, config.yaw_window, config.yaw_rate_poly_order, 1), decimals=dec
        ),
        "yaw_accel": np.round(
            derivative(heading, time_s, config.yaw_window, config.ec_yaw_accel_poly_order, 2), decimals=dec
        ),
    }


def two_frame_extended_comfort(
    current: FloatArray, previous: FloatArray, config: ScorerConfig = DEFAULT_CONFIG, gap_s: float | None = None
) -> FloatArray:
    """EC ``[B]`` (0 / 1) of plans ``current, previous [B, T, 11]`` started ``gap_s`` apart (None: the config's
    0.5 s) as ``SceneAggregator`` compares them: overlap ``current[:-k]`` vs ``previous[k:]`` with
    ``k = round(gap_s / 0.1)`` (at least 1), RMS of feature differences."""
    k = round((config.ec_observation_interval_s if gap_s is None else gap_s) / config.interval_s)
    if k < 1:
        raise ValueError(f"two frames {gap_s} s apart share no shifted overlap (need a gap of at least half a sample)")
    cur, prev = current[:, :-k], previous[:, k:]
    time_s = np.arange(cur.shape[1]) * config.interval_s
    f1 = extended_comfort_features(cur, time_s, config)
    f2 = extended_comfort_features(prev, time_s, config)
    ok = (
        (_rms(f1["acceleration"] - f2["acceleration"]) <= config.ec_accel_threshold_mps2)
        & (_rms(f1["jerk"] - f2["jerk"]) <= config.ec_jerk_threshold_mps3)
        & (_rms(f1["yaw_rate"] - f2["yaw_rate"]) <= config.ec_yaw_rate_threshold_rad_s)
        & (_rms(f1["yaw_accel"] - f2["yaw_accel"]) <= config.ec_yaw_accel_threshold_rad_s2)
    )
    return ok.astype(np.float64)
