T_BS:
  cols: 4
  rows: 1e300
  data: [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]
rate_hz: 200
gyroscope_noise_density: 1.6968e-04
gyroscope_random_walk: 1.9393e-05
accelerometer_noise_density: 2.0e-3
accelerometer_random_walk: 3.0e-3
