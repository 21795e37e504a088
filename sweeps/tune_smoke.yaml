# A tiny study for tests and CI: the smoke preset (2 epochs, 32x32 images), three trials.
#   dava-tune smoke                      # needs data/smoke.h5 (see conf/experiment/smoke.yaml)
# Keys: see sweeps/tune_active_layered.yaml.
study: smoke
n_trials: 3
direction: minimize
objective: val/loss_joint
sampler: {name: RandomSampler, seed: 0}
pruner: null
overrides: [experiment=smoke, model=active_layered, torch_threads=1]
params:
  trainer.lr: {type: float, low: 1.0e-4, high: 1.0e-2, log: true}
  model.heads: {type: int, low: 2, high: 4}
