"""The whole pipeline (``straw3d build``): photos and berry assets -> a verified, documented
dataset, incremental, resumable and parallel (docs/pipeline.md).

Public API: :func:`straw3d.pipeline.build.build_dataset`, :class:`straw3d.pipeline.config.BuildConfig`,
:func:`straw3d.pipeline.card.write_dataset_card`, and the executors in
:mod:`straw3d.pipeline.executors`.
"""
