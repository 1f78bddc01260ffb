"""GTRS interop: whole-vocabulary label shards -> the per-token score pickle GTRS / Hydra-MDP training reads.

GTRS's ``navsim/agents/tools/gen_vocab_score.py`` (``pdm_score_full_v2`` in ``navsim/evaluate/pdm_score.py``)
pickles one dict ``{token: {metric: array [V]}}``: for every scene token, one float16 array over the V vocabulary
rows (vocabulary order) per ``PDMResults`` sub-score and ``pdm_score``. Its trainer indexes
``pickle[token][metric]`` and ``[:, dropout_indices]``, so rows must be the vocabulary's rows in order. float16 is
that format's own dtype, kept on purpose (our label shards never store float16). What is written for each key, the
GTRS commit followed and how our labels differ from GTRS's own simulation: ``docs/gtrs.md``.
"""

from __future__ import annotations

import os
import pickle
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq

from dreamerad_data.labels.reader import open_label_shards, row_groups
from dreamerad_data.labels.schema import SceneLabels, table_to_labels
from dreamerad_data.shards import Manifest, check_outside_inputs
from eval.pdm.human_filter import SUB_SCORES

#: The pickle's metric keys in GTRS's order: the eight ``PDMResults`` sub-scores, then ``pdm_score``.
GTRS_METRICS: tuple[str, ...] = (*SUB_SCORES, "pdm_score")
#: GTRS's storage dtype (``.astype(np.float16)`` in ``pdm_score_full_v2``).
GTRS_DTYPE = np.float16
#: Pickle protocol 4: what ``pickle.dump`` writes by default on the Python versions GTRS runs on (3.8 - 3.13).
GTRS_PICKLE_PROTOCOL = 4
#: GTRS scores the full 4 s horizon.
DEFAULT_HORIZON_S = 4.0


@dataclass(frozen=True)
class GtrsExport:
    """What ``export_gtrs`` wrote: the pickle, its token count, V, the horizon [s], and the labels' human-filter
    setting and variant (recorded in their manifest)."""

    out: Path
    tokens: int
    vocabulary_size: int
    horizon_s: float
    human_filter: bool
    filter_variant: str


def scene_scores(labels: SceneLabels, horizon_index: int) -> dict[str, np.ndarray]:
    """One scene's GTRS entry: metric -> ``[V]`` float16 at horizon ``horizon_index`` (sub-scores, then the
    score as ``pdm_score``)."""
    values = {name: labels.sub_scores[:, horizon_index, i] for i, name in enumerate(SUB_SCORES)}
    values["pdm_score"] = labels.score[:, horizon_index]
    return {name: np.ascontiguousarray(values[name], dtype=GTRS_DTYPE) for name in GTRS_METRICS}


def check_whole_vocabulary(manifest: Manifest, source: str) -> int:
    """V of ``--all-candidates`` labels; a one-line ValueError naming ``--labels`` for any other label directory."""
    config = manifest.config
    labels = config.get("labels") or {}
    size = (config.get("vocabulary") or {}).get("size")
    if (labels.get("filter") or {}).get("all_candidates") is not True or config.get("candidates") != "filter":
        made = "given candidate sets" if str(config.get("candidates", "")).startswith("given") else (
            f"the per-scene filter (K = {config.get('k')})")
        raise ValueError(f"--labels {source}: GTRS export needs every vocabulary row in vocabulary order "
                         f"(dreamerad labels --all-candidates); these labels hold {made}")
    if not isinstance(size, int) or config.get("k") != size:
        raise ValueError(f"--labels {source}: K = {config.get('k')} for a {size}-entry vocabulary; expected K = V")
    return size


def horizon_index(manifest: Manifest, horizon_s: float, source: str) -> int:
    """Position of ``horizon_s`` among the labels' horizons (ValueError naming ``--horizon`` otherwise)."""
    horizons = [float(h) for h in (manifest.config.get("labels") or {}).get("horizons_s", [])]
    matches = [i for i, h in enumerate(horizons) if np.isclose(h, horizon_s)]
    if not matches:
        raise ValueError(f"--horizon {horizon_s:g}: not among the horizons of {source} ({horizons})")
    return matches[0]


def iter_labels(directory: str | Path, manifest: Manifest) -> Iterator[SceneLabels]:
    """Every scene of a verified label directory in manifest order, one row group in memory at a time."""
    for group in row_groups(directory, manifest):
        yield from table_to_labels(pq.ParquetFile(group.path).read_row_group(group.index))


def gtrs_score_dict(
    labels_dir: str | Path, horizon_s: float = DEFAULT_HORIZON_S, manifest: Manifest | None = None
) -> dict[str, dict[str, np.ndarray]]:
    """The GTRS dict of ``--all-candidates`` labels at ``horizon_s`` (every scene in label order); ``manifest`` the
    directory's verified manifest when the caller has it."""
    manifest = manifest or open_label_shards(labels_dir)
    size = check_whole_vocabulary(manifest, str(labels_dir))
    h = horizon_index(manifest, horizon_s, str(labels_dir))
    order = np.arange(size)
    out: dict[str, dict[str, np.ndarray]] = {}
    for labels in iter_labels(labels_dir, manifest):
        if not (np.array_equal(labels.candidate_index, order) and labels.candidate_valid.all()):
            raise ValueError(f"--labels {labels_dir}: scene {labels.token}: candidates are not the {size} vocabulary "
                             f"rows in order")
        if labels.token in out:
            raise ValueError(f"--labels {labels_dir}: scene {labels.token} is labelled twice")
        out[labels.token] = scene_scores(labels, h)
    return out


def _write_pickle(data: Any, out: Path) -> None:
    tmp = out.with_name(out.name + ".tmp")
    with open(tmp, "wb") as handle:
        pickle.dump(data, handle, protocol=GTRS_PICKLE_PROTOCOL)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, out)


def export_gtrs(
    labels_dir: str | Path, out: str | Path, horizon_s: float = DEFAULT_HORIZON_S, overwrite: bool = False
) -> GtrsExport:
    """Write the GTRS score pickle of the ``--all-candidates`` labels in ``labels_dir`` to ``out`` (``.pkl``).

    The whole dict is built in memory, as GTRS loads it (9 x V x 2 bytes per scene: 147 KB at V = 8192). ``out`` is
    written under ``<out>.tmp`` and renamed; an existing ``out`` is replaced only with ``overwrite``."""
    out = Path(out)
    if out.suffix.lower() != ".pkl":
        raise ValueError(f"--out must end in .pkl, got {out.name!r}")
    if out.exists() and not overwrite:
        raise ValueError(f"--out {out} exists (use --overwrite to replace it)")
    check_outside_inputs(out, [labels_dir])
    manifest = open_label_shards(labels_dir)
    data = gtrs_score_dict(labels_dir, horizon_s, manifest)
    out.parent.mkdir(parents=True, exist_ok=True)
    _write_pickle(data, out)
    labels = manifest.config.get("labels") or {}
    return GtrsExport(out, len(data), int(manifest.config["vocabulary"]["size"]), float(horizon_s),
                      bool(labels.get("human_filter")), str(labels.get("filter_variant", "")))
