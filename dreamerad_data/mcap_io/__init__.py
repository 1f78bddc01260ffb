"""Scenes <-> MCAP: Foxglove-schema visualisation channels plus one channel of the exact scene arrays.

The channel layout lives in ``layout`` and ``docs/mcap.md``; ``writer.write_mcap`` exports, ``reader``
imports. foxglove-schemas-protobuf / mcap-protobuf-support (extra ``viz``) are imported only when writing.
"""
