# A Puddle architecture file written for dmfb's tests from Puddle's documented format: a 5x6
# board of pin numbers, `_` for holes, a short last row (holes beyond), peripherals by "y, x".
board: [
  [ 0,  1,  2,  3,  4,  5],
  [ 6,  7,  _,  8,  9, 10],
  [11, 12, 13, 14, 15, 16],
  [17, 18, 19, 20, 21, 22],
  [23, 24, 25],
]

peripherals:
  "0, 0":
    type: Input
    pwm_channel: 3
    name: sample
  "1, 3":
    type: Output
    name: waste
  "3, 2":
    type: Heater
    pwm_channel: 4
    spi_channel: 1
  "2, 5":
    type: Magnet

pi:
  hv507:
    frequency: 500.0
