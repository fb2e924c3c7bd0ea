# Training recipe `cpu-mix`: the shipped CPU model (omnids/weights/omnids-cpu.pt, docs/results.md). The
# things-only CPU model is trained further on a mix of every family (things, house, urban sunny / cloudy /
# sunset, stress), things and house drawn twice as often as each other family (2 2 1 1 1 1):
#   omnids train --config cpu-mix --init omnids/weights/omnids-cpu-things.pt \
#       --data runs/r16/things runs/r16/house runs/r16/urban-sunny runs/r16/urban-cloudy \
#              runs/r16/urban-sunset runs/r16/stress --weights 2 2 1 1 1 1 --split train --out runs/r16/mix
# The step count fits a CPU session: 88 minutes on one thread of the 2-core development machine, beside
# other jobs. A machine with more time should raise train.steps (the one-cycle schedule anneals over the steps given).
description: "CPU model trained further on a mix of all scene families (the shipped model)"
requires_init: true
base: tiny
train:
  steps: 2000
  batch_size: 2
  lr: 2.0e-4
  ckpt_every: 25
  log_every: 5
  val_every: 400
