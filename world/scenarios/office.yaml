# an office: 8 rooms of 12 x 10.5 m on a 4 m corridor, 2 m doors
image: office.pgm
resolution: 0.25
origin: [0.0, 0.0, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
