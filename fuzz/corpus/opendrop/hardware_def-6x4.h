// A small OpenDrop-style hardware definition written for dmfb's import test: a 6x4 pad array
// wired in a serpentine to the high-voltage driver's outputs. Not a real board's file.

#define FluxlPad_width 6
#define FluxlPad_heigth 4

#define LE_pin   4    // latch enable
#define CLK_pin  24   // clock
#define DI_pin   23   // data in

/* FluxelID[x][y]: the driver output of the pad in column x, row y.
   Columns run left to right, rows top to bottom. */
const byte FluxelID [6][4] PROGMEM = {
{0, 1, 2, 3},
{7, 6, 5, 4},
{0x8, 9, 10, 11},   // hex is C too
{15, 14, 13, 12},
{16, 17, 18, 19},
{23, 22, 21, 20},
};

const byte pad_lookup_x [4] PROGMEM = {0, 1, 2, 3};
