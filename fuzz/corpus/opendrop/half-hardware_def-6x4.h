// A small OpenDrop-style hardware definition written for dmfb's import test: a 6x4 pad array
// wired in a serpentine to the high-voltage driver's outputs. Not a real board's file.

#define FluxlPad_width 6
#define FluxlPad_heigth 4

#define LE_pin   4    // latch enable
#define CLK_pin  24   // clock
#define DI_pin   23   // data in