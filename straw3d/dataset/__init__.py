"""The dataset stage: samples -> shards, manifest, verification, splits, COCO export, the
PyTorch loader, and imported annotated photos (docs/dataset_format.md)."""

from straw3d import public_api

__all__ = public_api(globals(), {
    "load_manifest": "straw3d.dataset.manifest",
    "iter_samples": "straw3d.dataset.torch_data",  # the samples of a dataset folder, decoded
    "verify_dataset": "straw3d.dataset.verify",
    "write_splits": "straw3d.dataset.splits",
    "export_coco": "straw3d.dataset.coco",
    "import_annotations": "straw3d.dataset.importers.build",  # annotated photos -> a dataset
})
