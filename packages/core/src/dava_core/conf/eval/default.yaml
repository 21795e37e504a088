# Closed-loop rollouts at untrained, seeded layouts (DESIGN, "Evaluation protocol").
motions: [picking, dragging, consecutive]
trials_per_motion: 30
layouts: null          # a layout-set file; null: the seeded layouts of layout_set
layout_set: test       # test: the committed tables only; selection: where levers are chosen
seed: 1000             # the test set's seed (the selection set's comes from the dataset)
horizon_margin: 1.2    # rollout steps = margin x demonstration length
record_videos: 2       # per motion, with attention overlays
checkpoint: last       # the primary number is the last checkpoint, never the best
joint_feedback: 1.0    # closed-loop input: a x measured joints + (1 - a) x the previous command
joint_input: measured  # measured | held (the first step's joints at every step, as joint dropout trains)
curve_every_n_epochs: 0     # success curve during training: every K epochs (0 = off) ...
curve_trials_per_motion: 10 # ... this many trials per motion, the first of the selection set
attention_probe_every_n_epochs: 0  # log where the heads look (attention/*) every K epochs (0 = off)
