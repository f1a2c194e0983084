# Straw3D-field: renders meant to teach a model real greenhouse strawberries (issue 22). The same
# rig, Cycles settings and lighting ranges as configs/straw3d.yaml; what differs is each lever of
# docs/render.md "Field realism", with the measurement that chose it (BENCHMARKS.md, "Field realism
# levers"; the real-photo figures are from benchmarks/synthetic_to_real.py, whose real crops are a
# test set: nothing below was tuned on them beyond what the comments say).
# On the 24 real greenhouse berries (field_ablation-20261225T131719Z.json: 9 berries x 24 views,
# cpu-small, 3 seeds) this config gives e_top 51.4 / e_tip 108.8 px / e_phi 62.5 deg; the levers
# that buy the most are the backdrop, the scene and the field views. Issue 22's targets (e_tip <= 25,
# e_top <= 30 px) are not met. Render cost 1.77x configs/straw3d.yaml's per view (same run file).
# `straw3d build --config configs/straw3d-field.yaml` (127 field-look procedural berries x 84 views).
# Every random choice derives from `seed` (straw3d.seeds); each sample records its own seed.
seed: 20240501

render:
  image_size: 256
  # Views a field camera has of a hanging berry, calyx side included (theta in [-90, 90]; the
  # paper's metrics use the folded |theta|). Elevation -30..30 deg: the top is visible in 48.8 % of
  # views against 4.8 % for the paper's grid (field_views-20261222T140944Z.json). Roll over the whole
  # circle: the paper's phi is uniform, and a camera may be held or mounted any way round, so the
  # model has to read the direction from the berry, not from gravity.
  views: {mode: field, count: 84, elevation_deg: [-30.0, 30.0], azimuth_deg: [-180.0, 180.0],
          roll_deg: [-180.0, 180.0]}
  theta: {start: 0.0, stop: 90.0, num: 12}   # unused in field mode (kept at the default)
  n_phi: 7
  camera: {focal_mm: 45.0, sensor_width_mm: 17.3, width_px: 3264, height_px: 2448, distance_m: 0.30}
  crop_margin: 0.08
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
  roughness: 0.35        # the berry's own (berry.yaml material.roughness, synth-berries --look field: 0.6) wins
  texture_max_px: 1024
  background: [0, 0, 0]  # under the backdrop: recorded, not seen
  # The calyx stays in the picture: a real crop always shows the green sepals at the top, the
  # strongest cue of where the top is (the paper's masked Straw3D crops have none).
  mask_calyx: false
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
    randomise: true
  # Context: the peduncle the berry hangs from (it meets the calyx at the top), a leaf or none in
  # front, neighbours touching, and behind it the procedural greenhouse backdrop (render.backdrop). Occlusion is allowed,
  # not forced (occluded_fraction from 0): real crops are mostly whole berries.
  scene:
    enabled: true
    peduncle: {enabled: true, length_m: [0.015, 0.035], radius_m: [0.0008, 0.0014], bend_deg: [10.0, 50.0],
               picking_fraction: [0.35, 0.65]}
    leaves: {count: [0, 1], length_m: [0.03, 0.07], width_ratio: [0.45, 0.7], teeth: [9, 16], gap_m: [0.003, 0.04]}
    # One or two other berries of the folder touching it (beside, behind or in front): real crops
    # almost always have a neighbour against the berry, as sharp as it is.
    neighbours: {count: [1, 2], folder: null, scale: [0.8, 1.2]}
    occluded_fraction: [0.0, 0.3]
    max_tries: 12
    occluder_lighting: true
    mask_samples: 4
  # Behind the berry: an out-of-focus greenhouse (leaves, stems, red neighbours at the crop's edge),
  # drawn per view (straw3d.render.backdrop). A folder of your own background photos instead:
  # backdrop: {mode: photos, folder: data/backgrounds}.
  backdrop: {mode: procedural, blur_px: [1.5, 6.0], leaves: [3, 10], stems: [0, 3], berries: [0, 2]}
  # Crops cut as a detector gives them, not the exact box.
  crop_jitter: {enabled: true, scale: [0.9, 1.15], shift: 0.06}
  # The greenhouse camera: a 58..115 photo-pixel window grown to 256 (as import-annotations grows a
  # real crop), defocus, motion, noise, JPEG, white balance, exposure. Sharpness (variance of the
  # Laplacian) of the YCB crops 303 -> 9.9, real crops 14.6 (sensor-20261222T144926Z.json).
  sensor:
    enabled: true
    window_px: [58, 115]
    defocus_sigma_px: [0.0, 0.4]
    motion_length_px: [0.0, 0.3]
    noise_std: [1.0, 3.0]
    shot_noise: [1.0, 4.0]
    jpeg: true
    jpeg_quality: [70, 95]
    white_balance: [0.92, 1.08]
    exposure_gain: [0.8, 1.25]
    gamma: [0.85, 1.15]
    # In-camera sharpening: with it the berry's inside measures 17.9 (variance of the Laplacian,
    # median), real crops 18.1; without it 2.7 (sensor-20261225T111703Z.json, 24 views of a
    # field-look berry over the backdrop).
    sharpen: [1.0, 3.0]
  device: auto
  threads: 0
  worker_timeout_s: 1800.0

build:
  # Field-look procedural berries (synth-berries --version 2 --look field: ripe, conic/heart/wide,
  # low-contrast achene dimples, matte skin; docs/berry_asset.md "Field-like berries").
  synthetic: {n: 127, seed: 0, faces: 4000, texture_px: 512, version: 2, look: field}
  berries: build/field/berries
  photos: null
  out: build/straw3d-field
  executor: local
  address: null
  shared_fs: false
  workers: 1
  retries: 1
  timeout_s: 3600
  card: {contact_sheets: 6}
