# Straw3D: the configuration that reproduces the default dataset.
# Every random choice derives from `seed` (straw3d.seeds); each sample records its own seed.
seed: 20240501

# Render stage (straw3d.render.config.RenderConfig; unknown keys are errors).
render:
  image_size: 256
  # 12 out-of-plane angles x 7 in-plane angles = 84 views per berry (the paper's count).
  theta: {start: 0.0, stop: 90.0, num: 12}
  n_phi: 7
  # The paper's rig: Olympus E-50 (Four Thirds), 45 mm lens, ~30 cm from the berry.
  camera: {focal_mm: 45.0, sensor_width_mm: 17.3, width_px: 3264, height_px: 2448, distance_m: 0.30}
  crop_margin: 0.08
  # Cycles (CPU by default); speed/quality measured in benchmarks/results/render.md:
  # 4 samples + OpenImageDenoise (fast network, no prefilter) beat 16 samples undenoised.
  samples: 4
  adaptive: true
  adaptive_threshold: 0.02
  max_bounces: 3
  diffuse_bounces: 2
  glossy_bounces: 1
  denoise: true
  denoiser: OPENIMAGEDENOISE
  denoise_prefilter: NONE
  denoise_quality: FAST
  material: principled
  roughness: 0.35
  texture_max_px: 1024
  background: [0, 0, 0]
  mask_calyx: true
  write_depth: false
  visibility_tolerance: 0.03
  lighting:
    sun_elevation_deg: [20.0, 70.0]
    sun_azimuth_deg: [-70.0, 70.0]
    sun_strength: [2.5, 5.0]
    sun_temperature_k: [4500.0, 6500.0]
    sun_angle_deg: [0.5, 3.0]
    sky_strength: [0.3, 0.9]
    sky_color: [0.55, 0.7, 1.0]
  device: auto
  threads: 0
  worker_timeout_s: 1800.0

# Pipeline (straw3d.pipeline.config.BuildConfig): `straw3d build --config configs/straw3d.yaml`,
# `make straw3d`. Relative paths are relative to the directory you run from (the repository root).
build:
  # Berry assets (berries/<id>/berry.yaml + mesh); reconstructed assets are added here too.
  # `make straw3d` imports the bundled YCB strawberry here when it is missing.
  berries: data/berries
  # Optional: one sub-folder of turntable photos per berry (data/photos/<id>/*.jpg); those without
  # an asset are reconstructed (photogrammetry add_berry) before rendering.
  photos: null
  out: build/straw3d
  executor: local        # local worker processes, or ray (with address: an existing cluster)
  address: null
  shared_fs: false       # ray: false sends each berry's files with its job (no shared disk needed);
                         # true when every node sees data/ and build/ at the same path (docs/pipeline.md)
  workers: 1             # berries rendered at once; Blender threads = cores / workers. On 2 cores one
                         # 2-thread worker beat two 1-thread workers (4.49 vs 4.02 views/s, BENCHMARKS.md)
  retries: 1             # a failing berry is tried once more, then reported
  timeout_s: 3600        # one berry's job (reconstruct or render 84 views)
  reconstruct: {}        # add_berry's settings, e.g. {background: white, berries: {b1: {top: ...}}} (docs/pipeline.md)
  card: {contact_sheets: 4}
