"""Report the Blender build and the Cycles devices it can see (``straw3d`` records it in manifests).

Run as ``python -m blender_scripts.probe JOB.json RESULT.json``.
"""

import bpy  # noqa: I001  -- first import, before anything that may bundle another Embree

import json
import sys


def main(job_path: str, result_path: str) -> None:
    with open(job_path) as f:
        json.load(f)
    prefs = bpy.context.preferences.addons["cycles"].preferences
    devices = {}
    for kind in ("OPTIX", "CUDA", "HIP", "ONEAPI", "METAL"):
        try:
            prefs.compute_device_type = kind
            prefs.refresh_devices()
            found = [d.name for d in prefs.devices if d.type == kind]
        except TypeError:  # this build does not know the backend
            found = []
        if found:
            devices[kind] = found
    result = {
        "blender_version": bpy.app.version_string,
        "build_hash": bpy.app.build_hash.decode() if isinstance(bpy.app.build_hash, bytes) else str(bpy.app.build_hash),
        "gpu_devices": devices,
    }
    with open(result_path, "w") as f:
        json.dump(result, f)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
