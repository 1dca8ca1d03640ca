# an 8 x 8 maze of 5 m cells, 0.5 m walls, carved from seed 7 with 4 extra openings
image: maze.pgm
resolution: 0.25
origin: [0.0, 0.0, 0.0]
negate: 0
occupied_thresh: 0.65
free_thresh: 0.196
