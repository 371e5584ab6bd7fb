# The simulated robot (sim.launch.py).
/sbj/sim:
  ros__parameters:
    publish_rate_hz: 200.0
    ball: true
    start_amplitude_deg: 20.0
    encoder_noise_deg: 0.01
