# Small and fast, for the tests: a 3 s bouncing reference (2 Hz, low), a tiny network, few epochs.
name: ci
seed: 7
reference: {synthetic: bouncing, pace_hz: 2.0, amplitude: low, duration_s: 3.0, ramp_s: 0.5, seed: 107, pad_samples: 200}
stroke_mode: terminate
tolerance_n: 10
ilc:
  m: 200
  decimation: 10
  hidden: 16
  v_max: 5.0
  buffer_size: 9000
  init_points: 3000
  p_offsets: 3
  offset_range_n: 10.0
  max_unimproved: 3
  max_iterations: 4
  threads: 1
  offset_mode: least_squares
  refine_steps: 100
  train: {epochs: 40, max_fail: 10, goal: 0.0001}
output: {rerun: "off"}
