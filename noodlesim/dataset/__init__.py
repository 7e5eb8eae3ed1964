"""Datasets of grasp episodes: generation, the on-disk format, validation, replay and summaries.

The format is specified in ``docs/dataset_format.md`` (schema version :data:`schema.SCHEMA_VERSION`).
"""
