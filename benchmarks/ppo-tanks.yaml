model:
  resource_context: true
train:
  lr: 3.0e-5
  lr_max: 1.0e-4
  temperature_start: 0.5
  temperature_end: 0.3
  freeze_encoder_steps: 0
  curriculum: [[0.0, 110]]
  checkpoint_every_s: 300
