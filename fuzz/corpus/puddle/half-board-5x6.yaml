# A Puddle architecture file written for dmfb's tests from Puddle's documented format: a 5x6
# board of pin numbers, `_` for holes, a short last row (holes beyond), peripherals by "y, x".
board: [
  [ 0,  1,  2,  3,  4,  5],
  [ 6,  7,  _,  8,  9, 10],
  [11, 12, 13, 14, 15, 16],
  [17