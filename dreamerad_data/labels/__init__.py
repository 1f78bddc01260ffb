"""Reward labels: per-scene filtered vocabularies scored by ``eval.pdm`` at eight horizons, in Parquet shards.

``filter`` (the paper's end-state filter), ``schema`` (the label table), ``pipeline`` (one scene), ``backends``
(in-process, process pool, Ray), ``job`` (a resumable run into shards), ``reader`` (streaming shuffled reader).
"""
