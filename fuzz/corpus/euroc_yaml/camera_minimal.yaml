T_BS:
  cols: 4
  rows: 4
  data: [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]
rate_hz: 20
resolution: [256, 256]
camera_model: "pinhole"
intrinsics: [257.27, 258.0, 127.44, 128.17]
distortion_model: radtan
distortion_coefficients: [0, 0, 0, 0]
---
