# The tool-use demonstrations written by `dava-collect` (DESIGN, "Contracts: Dataset").
name: tooluse
path: ${paths.data_dir}/${data.name}.h5
image_height: 64
image_width: 64
batch_size: 5
num_workers: 0
motion_repeat:         # each training episode of a motion k times per epoch (1 = once)
  picking: 1
  dragging: 1
  consecutive: 1
pick_after_drag_copies: 0  # k > 0: each consecutive episode's pick half also k times, started afresh
bucket_by_length: true # batches of equal-length episodes: ~30% fewer recurrent steps per epoch
frame_gain: 0.0        # > 0: model input = (frame - mean training frame) x gain (dava_core.models.frame)
augment:               # training-time augmentation, 0 = off (dava_core.data.datamodule.AugmentConfig)
  brightness: 0.0      # max shift of a sequence's pixels ([0, 1] units)
  contrast: 0.0        # max relative contrast change about the sequence mean
  image_noise: 0.0     # per-pixel Gaussian std
  joint_noise: 0.0     # Gaussian std on the input joints (normalised units; targets stay clean)
  joint_dropout: 0.0   # P(a sequence's input joints are held at its first frame: read the motion from images)
  image_hold: 0.0      # P(a sequence's images are held at its first frame over its first steps)
  image_hold_steps: 0  # how many: 1..k drawn per sequence (the start must come from frame 0)
  image_hold_at: start # start: the first frame; stages: also before each later start from neutral
  tail_hold_steps: 0   # each sequence continued this many steps at its final rest (in the loss)
  tail_hold_skip: []   # motions without it (dragging: consecutive picks on from where it ends)
