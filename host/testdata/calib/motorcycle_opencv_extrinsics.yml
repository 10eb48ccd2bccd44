%YAML 1.2
---
image_width: 741
image_height: 500
K1: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 1044.6736651169167, 0., 326.73600006103516, 0.,
       1044.6736651169167, 254.87699890136719, 0., 0., 1. ]
D1: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ 0., 0., 0., 0., 0. ]
K2: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 1044.6736651169167, 0., 326.73600006103516, 0.,
       1044.6736651169167, 254.87699890136719, 0., 0., 1. ]
D2: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ 0., 0., 0., 0., 0. ]
R: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 1., 0., 0., 0., 1., 0., 0., 0., 1. ]
T: !!opencv-matrix
   rows: 3
   cols: 1
   dt: d
   data: [ -0.19300100000000001, 0., 0. ]
