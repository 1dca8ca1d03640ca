# a 6 x 6 maze of 6 m cells, 0.5 m walls, carved from seed 7 with 6 extra openings
image: maze.pgm
resolution: 0.25
origin: [0.0, 0.0, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
