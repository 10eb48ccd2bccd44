image_width: 741
image_height: 500
camera_name: motorcycle_left
camera_matrix:
  rows: 3
  cols: 3
  data: [1044.6736651169167, 0.0, 326.73600006103516, 0.0, 1044.6736651169167, 254.8769989013672, 0.0, 0.0, 1.0]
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
  data: [1044.6736651169167, 0.0, 326.73600006103516, 0.0, 0.0, 1044.6736651169167, 254.8769989013672, 0.0, 0.0, 0.0, 1.0, 0.0]
