# Control errors of the back somersault in pike (data/recordings/back_pike), after the paper's
# Sec. 6: "the influence of typical control errors on somersault performance can be studied".
#   somersault study data/studies/back_pike_control_errors.yaml --recording back_pike --out out/study
# Perturbation specs and grid axis paths: harness/perturbations.py; keys: harness/study.py.
name: back_pike_control_errors
tolerance_deg: 30             # completed if the trunk's rotation at landing is within 360 +- 30 deg
horizon_after_landing_s: 0.4  # simulate until 0.4 s after the reference landing
fmu: {step: 0.001}            # communication step of the FMU co-simulation [s]
direct: {rtol: 1.0e-8, atol: 1.0e-8}
runs:
  - label: nominal
  - label: all joints 20 ms late
    shift: {all: 0.02}
  - label: all joints 20 ms early
    shift: {all: -0.02}
  - label: elbow off for 0.1 s in the flight
    off: {elbow: {start: 0.6, duration: 0.1}}
  - label: hip tremor 5 N m
    noise: {sigma: {hip: 5.0}, seed: 1, spacing: 0.05}
grids:
  - axes: {gain.hip: {from: 0.9, to: 1.1, num: 5}}
  - axes: {gain.shoulder: {from: 0.9, to: 1.1, num: 5}}
  - axes: {gain.hip: [0.9, 1.1], gain.shoulder: [0.9, 1.1]}   # both wrong together
