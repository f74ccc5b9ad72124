# The plant's actuation delay steps from 0.03 s to 0.1 s mid-lap; the controller estimates
# t_a and K_delta online (`auto`). Run: dartmpc run examples/actuation_step.yaml --out out/step
# (out/step/actuation.png: estimate, bound and the value in use against the truth).
name: actuation-step
track: dart-short
controller: plan-a
compensation: full
compute_delay: paper
actuation_delay: 0.03
actuation_delay_schedule: [{t: 18.0, delay: 0.1}]
assumed_actuation_delay: auto
assumed_steering_lag: auto
