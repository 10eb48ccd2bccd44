image_width: 320
image_height: 240
camera_name: sim_qvga_right
camera_matrix:
  rows: 3
  cols: 3
  data: [320.0, 0.0, 159.5, 0.0, 320.0, 119.5, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [0.0, 0.0, 0.0, 0.0, 0.0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
projection_matrix:
  rows: 3
  cols: 4
  data: [320.0, 0.0, 159.5, -48.0, 0.0, 320.0, 119.5, 0.0, 0.0, 0.0, 1.0, 0.0]
