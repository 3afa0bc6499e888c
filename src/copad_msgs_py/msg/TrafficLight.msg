# One signal head at one time (a row of the DAIR-V2X-Seq traffic-light CSV).
uint8 COLOR_UNKNOWN = 0
uint8 COLOR_RED = 1
uint8 COLOR_YELLOW = 2
uint8 COLOR_GREEN = 3

geometry_msgs/Point position  # position of the signal head [m]
float64 direction             # direction the light faces / governs [rad], as in the CSV
string lane_id                # lane it controls ("" when unknown)
# Up to three phases ahead: colour (COLOR_*) and its remaining time [s] (negative when unknown).
uint8[3] colors
float32[3] remaining
