#define FLUXELS_X 4
#define FLUXELS_Y 2
