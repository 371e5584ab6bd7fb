# Parameters of the juggling graph, shared by sim.launch.py and robot.launch.py
# (ros2 run ... --ros-args --params-file this file works too). See docs/architecture.md.
/sbj/tables:
  ros__parameters:
    amplitudes_deg: [20.0, 21.0, 22.0, 23.0, 24.0, 25.0, 26.0, 27.0, 28.0, 28.5, 29.0, 29.5, 30.0]
    build_missing: true
    build_jobs: 2
/sbj/deviation:
  ros__parameters:
    max_sample_gap_s: 0.02
    give_up_after_s: 0.04
/sbj/commander:
  ros__parameters:
    amplitudes_deg: [20.0, 21.0, 22.0, 23.0, 24.0, 25.0, 26.0, 27.0, 28.0, 28.5, 29.0, 29.5, 30.0]
    amplitude_deg: 20.0
    amplitude_step_interval: 10
    feedback: nearest
