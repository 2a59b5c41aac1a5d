# The whole jump of the back somersault in pike, from the recording's first sample (before the
# touchdown) through the take-off push to the landing, with joint feedback around the reference
# motion: open loop, the support phase amplifies any torque error ~1e6-fold and the nominal run does
# not land like the reference; with omega = 40 rad/s it does (0.5 deg on the direct engine). The
# perturbations act on the feedforward (inverse-dynamics) torques; the feedback goes on, so an
# outcome here is what the athlete's posture control leaves of a control error.
#   somersault study data/studies/back_pike_full_jump_feedback.yaml --recording back_pike --out out/study_full
name: back_pike_full_jump_feedback
start: recording
feedback: {omega: 40.0, zeta: 1.0}
tolerance_deg: 30
horizon_after_landing_s: 0.4
fmu: {step: 0.001}
direct: {rtol: 1.0e-8, atol: 1.0e-8}
runs:
  - label: nominal
  - label: all joints 20 ms late
    shift: {all: 0.02}
  - label: elbow off for 0.1 s in the flight
    off: {elbow: {start: 0.6, duration: 0.1}}
  - label: knee off for 0.1 s in the support phase
    off: {knee: {start: 0.2, duration: 0.1}}
grids:
  - axes: {gain.hip: {from: 0.9, to: 1.1, num: 5}}
  - axes: {gain.shoulder: {from: 0.9, to: 1.1, num: 5}}
  - axes: {gain.knee: [0.8, 0.9, 1.1, 1.2]}
