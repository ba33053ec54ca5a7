"""The paper's evaluation table as pure functions of predicted and true offsets (numpy).

Errors are in the true camera's frame: longitudinal along its heading, lateral to its
left; location error is the Euclidean distance; yaw error the wrapped absolute difference.
"""

from __future__ import annotations

import numpy as np

RECALL_M = (1.0, 3.0, 5.0)
RECALL_DEG = (1.0, 3.0, 5.0)
BIAS_INLIER_M = 5.0


def pose_errors(T_pred: np.ndarray, T_true: np.ndarray) -> dict[str, np.ndarray]:
    """``(N, 3)`` offsets (forward m, left m, yaw rad) -> per-frame absolute errors."""
    T_pred = np.asarray(T_pred, dtype=float)
    T_true = np.asarray(T_true, dtype=float)
    d = T_pred[:, :2] - T_true[:, :2]
    c, s = np.cos(T_true[:, 2]), np.sin(T_true[:, 2])
    lon = c * d[:, 0] + s * d[:, 1]
    lat = -s * d[:, 0] + c * d[:, 1]
    dyaw = np.arctan2(np.sin(T_pred[:, 2] - T_true[:, 2]), np.cos(T_pred[:, 2] - T_true[:, 2]))
    return {
        "location_m": np.hypot(d[:, 0], d[:, 1]),
        "lateral_m": np.abs(lat),
        "longitudinal_m": np.abs(lon),
        "yaw_deg": np.degrees(np.abs(dyaw)),
        "lateral_signed_m": lat,  # + = estimate left of the truth
        "longitudinal_signed_m": lon,  # + = estimate ahead of the truth
    }


def summary_table(errors: dict[str, np.ndarray]) -> dict[str, float]:
    """The paper's table: mean/median location, lateral/longitudinal recall at 1/3/5 m (%),
    mean/median yaw, yaw recall at 1/3/5 deg (%)."""
    n = len(errors["location_m"])
    if n == 0:
        raise ValueError("no frames to summarise")
    row: dict[str, float] = {"frames": float(n)}
    row["location_mean_m"] = float(np.mean(errors["location_m"]))
    row["location_median_m"] = float(np.median(errors["location_m"]))
    for r in RECALL_M:
        row[f"lateral_recall_{r:g}m_pct"] = float(100 * np.mean(errors["lateral_m"] < r))
    for r in RECALL_M:
        row[f"longitudinal_recall_{r:g}m_pct"] = float(100 * np.mean(errors["longitudinal_m"] < r))
    row["yaw_mean_deg"] = float(np.mean(errors["yaw_deg"]))
    row["yaw_median_deg"] = float(np.median(errors["yaw_deg"]))
    for r in RECALL_DEG:
        row[f"yaw_recall_{r:g}deg_pct"] = float(100 * np.mean(errors["yaw_deg"] < r))
    if "lateral_signed_m" in errors:
        # Systematic offsets (not in the paper): the mean signed error of the frames within
        # BIAS_INLIER_M, where failures (spread over the search range) do not swamp it.
        near = errors["location_m"] < BIAS_INLIER_M
        if near.any():
            row["lateral_bias_m"] = float(np.mean(errors["lateral_signed_m"][near]))
            row["longitudinal_bias_m"] = float(np.mean(errors["longitudinal_signed_m"][near]))
    return row


def format_table(rows: dict[str, dict[str, float]]) -> str:
    """A markdown table, one row per method/split."""
    cols = RECALL_COLUMNS
    head = "| method | frames | " + " | ".join(c[1] for c in cols) + " |"
    sep = "|" + "---|" * (len(cols) + 2)
    lines = [head, sep]
    for name, row in rows.items():
        vals = " | ".join(f"{row[k]:.2f}" for k, _ in cols)
        lines.append(f"| {name} | {int(row['frames'])} | {vals} |")
    return "\n".join(lines)


# ---------------------------------------------------------------------- the paper's tables
# Which table a data set's results go in, and its columns (key, header); None = a blank cell.
PAPER_TABLES = {
    "kitti": ("Table 1 (KITTI)", None),
    "ford": ("Table 2 (Ford multi-AV)", None),
    "vigor": (
        "Table 3 (VIGOR)",
        [
            ("location_mean_m", "mean m"),
            ("location_median_m", "median m"),
            ("yaw_mean_deg", "yaw mean deg"),
            ("yaw_median_deg", "yaw median deg"),
        ],
    ),
    "oxford": ("Table 4 (Oxford RobotCar)", None),
}
RECALL_COLUMNS = [
    ("location_mean_m", "mean m"),
    ("location_median_m", "median m"),
    ("lateral_recall_1m_pct", "lat@1"),
    ("lateral_recall_3m_pct", "lat@3"),
    ("lateral_recall_5m_pct", "lat@5"),
    ("longitudinal_recall_1m_pct", "lon@1"),
    ("longitudinal_recall_3m_pct", "lon@3"),
    ("longitudinal_recall_5m_pct", "lon@5"),
    ("yaw_mean_deg", "yaw mean"),
    ("yaw_median_deg", "yaw median"),
    ("yaw_recall_1deg_pct", "yaw@1"),
    ("yaw_recall_3deg_pct", "yaw@3"),
    ("yaw_recall_5deg_pct", "yaw@5"),
]
LAYOUT_TO_TABLE = {"highlyaccurate": "kitti", "synthetic": "kitti", "synthetic-panorama": "vigor"}


def _cell(row: dict, key: str) -> str:
    v = row.get(key)
    return "-" if v is None else f"{v:.2f}"


def format_paper_table(dataset: str, rows: dict[str, dict[str, float]]) -> str:
    """The paper's table for ``dataset`` (``kitti``, ``ford``, ``vigor``, ``oxford``) as markdown.

    ``rows`` maps a row name to a :func:`summary_table` row. KITTI (Table 1) and Ford (Table 2):
    one row per split with mean/median location, lateral and longitudinal recall at 1/3/5 m,
    mean/median yaw and yaw recall at 1/3/5 deg. VIGOR (Table 3): one row per (area,
    orientation), e.g. ``cross-test aligned`` and ``cross-test unknown``, with mean/median
    location and mean/median yaw; the yaw columns of aligned rows are blank (their yaw is
    given). Oxford (Table 4): one line with mean and median location for each of test1-3 (the
    rows named ``test1``, ``test2``, ``test3``; a missing one is blank).
    """
    if dataset not in PAPER_TABLES:
        raise ValueError(f"no paper table for data set {dataset!r}; one of {sorted(PAPER_TABLES)}")
    title, cols = PAPER_TABLES[dataset]
    if dataset == "oxford":
        tests = ("test1", "test2", "test3")
        head = "| " + " | ".join(f"{t} mean m | {t} median m" for t in tests) + " |"
        cells = []
        for t in tests:
            r = rows.get(t, {})
            cells += [_cell(r, "location_mean_m"), _cell(r, "location_median_m")]
        frames = ", ".join(f"{t}: {int(rows[t]['frames'])}" for t in tests if t in rows)
        lines = [
            f"{title} (frames {frames})",
            "",
            head,
            "|" + "---|" * 6,
            "| " + " | ".join(cells) + " |",
        ]
        return "\n".join(lines)
    cols = cols or RECALL_COLUMNS
    lines = [title, "", "| row | frames | " + " | ".join(h for _, h in cols) + " |"]
    lines.append("|" + "---|" * (len(cols) + 2))
    for name, row in rows.items():
        aligned = dataset == "vigor" and name.endswith("aligned")
        vals = ["-" if aligned and k.startswith("yaw") else _cell(row, k) for k, _ in cols]
        lines.append(f"| {name} | {int(row['frames'])} | " + " | ".join(vals) + " |")
    return "\n".join(lines)
