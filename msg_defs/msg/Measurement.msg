# One calibration measurement record (docs/model.md, "The calibration procedure"): the leg inputs
# with the probe touching the measuring plane and the table offset that puts the mark under
# the ball. SI units (REP 103).

uint8 KIND_HOME=0                # home record: legs equal, defines the table origin
uint8 KIND_POSE=1                # a tilted pose

std_msgs/Header header
string campaign_id               # the measurement campaign this record belongs to
uint32 index                     # position of the record within the campaign
uint8 kind                       # KIND_HOME or KIND_POSE

float64 plane_z                  # [m] height of the measuring plane above the base
float64[3] legs                  # [m] leg inputs s1, s2, s3
float64 table_x                  # [m] table offset x_m from the table origin
float64 table_y                  # [m] table offset y_m from the table origin
float64 commanded_tilt           # [rad] commanded tilt of the focus axis from z
float64 commanded_azimuth        # [rad] commanded azimuth of the focus axis about z
float64 touch_resolution         # [m] how finely the touch point was found along the probed
                                 # path (slow feed x servo period of the probe latch); 0 = not
                                 # stated (records made before the probing procedure)
