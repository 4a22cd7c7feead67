# Settings of the shipped default policy (agent/policies/default.pt); its card is agent/policies/default.md.
# From scratch, no demonstrations, no PD pilot anywhere in training:
#   agent-train --udp PORT --config agent/policies/default-train.yaml --steps 300000 --seed 0
# The defaults (the td3 preset, the task's train: part) plus faster training starts: exploring
# starts in motion also get up to 10 m/s toward the target and up to ±0.5 rad of roll/pitch, so
# the critic sees the fast, tilted flight a time-optimal pilot flies (the final velocity is free:
# the fastest flight crosses the success sphere at speed).
task:
  train:
    velocity_toward_mps: 10.0
    tilt_max_rad: 0.5
