# @package _global_
# The quick recipe on 32x32 frames: the same demonstrations, rendered at a quarter of the
# pixels (data/quick32.h5; `make table TABLE_PRESET=quick32` collects it in about 40 s, as
# `dava-collect --out data/quick32.h5 --image-size 32 --jitter 0.03 --demos-per-layout 2
# --seed 1`), and the four attention variants' FCNs
# at strides 2, 2, 1, so their attention maps stay 8x8 as at 64x64 (recipe/quick32/). An
# Active+Layered epoch costs 2.5x less (benchmarks/bench_epoch.py --only 32x32;
# docs/performance.md); its three seeds on the selection layouts are lever `images_32`
# (docs/models.md, "Where it stands"). The rollouts render at the checkpoint's size, 32x32.
#   make table TABLE_PRESET=quick32 SEEDS=0,1,2
#   dava-train --multirun --config-dir sweeps --config-name table1 experiment=quick32
defaults:
  - quick
  - _self_
preset: quick32
data:
  name: quick32
  image_height: 32
  image_width: 32
