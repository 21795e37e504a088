# Recipe search for Active+Layered on the quick32 preset (32x32 frames, about 25 minutes per
# 100-epoch fit on one of the 2 cores beside two others), the objective the closed loop's
# success on the selection layouts (a rollout objective always runs there; the test layouts
# are for the committed tables). One seed per trial: a winner is a candidate, taken only when
# it holds over three seeds as a lever (docs/models.md, "How a change is measured").
#   dava-tune quick32 torch_threads=1 --trials-this-run 3 &   # three workers share the study:
#   dava-tune quick32 torch_threads=1 --trials-this-run 3 &   # start the same command three
#   dava-tune quick32 torch_threads=1 --trials-this-run 3 &   # times (sqlite, one machine)
#   dava-tune quick32 --report-only                           # reports/al-quick32/
# The space: the levers the lever tables left open. The peak rate and Adam's beta2 against the
# loss spikes that take seeds down; no tail hold after a drag against the label clash with
# the consecutive pick; the input-joint noise (eipl and RoboManipBaselines train with far more).
study: al-quick32
storage: null
n_trials: 16
direction: maximize
objective: success/rate       # the mean over the three motions, 30 selection layouts each
prune_metric: null            # null: val/loss_joint (negated), every 10 epochs
sampler: {name: TPESampler, seed: 0, n_startup_trials: 6}
pruner: {name: MedianPruner, n_startup_trials: 4, n_warmup_steps: 40}
experiment: dava-tune
heartbeat_s: 60
max_consecutive_failures: 3
overrides:
  - experiment=quick32
  - model=active_layered
  - eval.record_videos=0
  - eval.curve_every_n_epochs=0
params:
  trainer.lr: {type: float, low: 1.0e-3, high: 3.0e-3, log: true}
  trainer.adam_beta2: {type: categorical, choices: [0.99, 0.999]}
  data.augment.tail_hold_skip: {type: categorical, choices: [[], [dragging]]}
  data.augment.joint_noise: {type: float, low: 0.0, high: 0.05}
