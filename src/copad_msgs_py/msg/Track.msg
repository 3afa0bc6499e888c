# One tracked object at one observation time, in the world frame of the enclosing TrackArray.
# Units: metres, radians, metres per second. Frame: the header.frame_id of the TrackArray
# (a projected map frame such as the DAIR-V2X-Seq UTM-like frame; x east, y north).

# --- where the track comes from
uint8 SOURCE_UNKNOWN = 0
uint8 SOURCE_VEHICLE = 1      # the automated vehicle's own tracker
uint8 SOURCE_ROADSIDE = 2     # the roadside unit's tracker (received over V2X)
uint8 SOURCE_FUSED = 3        # output of copad_fusion
uint8 SOURCE_GROUND_TRUTH = 4 # simulator truth (synthesized scenes only)

# --- object type, as the DAIR-V2X-Seq `type` column
uint8 TYPE_UNKNOWN = 0
uint8 TYPE_VEHICLE = 1
uint8 TYPE_BICYCLE = 2
uint8 TYPE_PEDESTRIAN = 3
uint8 TYPE_UNKNOWN_UNMOVABLE = 4

# --- object sub-type, as the DAIR-V2X-Seq `sub_type` column
uint8 SUB_TYPE_UNKNOWN = 0
uint8 SUB_TYPE_CAR = 1
uint8 SUB_TYPE_VAN = 2
uint8 SUB_TYPE_TRUCK = 3
uint8 SUB_TYPE_BUS = 4
uint8 SUB_TYPE_PEDESTRIAN = 5
uint8 SUB_TYPE_CYCLIST = 6
uint8 SUB_TYPE_TRICYCLIST = 7
uint8 SUB_TYPE_MOTORCYCLIST = 8
uint8 SUB_TYPE_BARROWLIST = 9
uint8 SUB_TYPE_TRAFFICCONE = 10

# --- dataset role tag, as the DAIR-V2X-Seq `tag` column (AGENT_n carries n in agent_index)
uint8 TAG_OTHERS = 0
uint8 TAG_AV = 1              # the ego vehicle
uint8 TAG_TARGET_AGENT = 2    # the agent scored by the official benchmark
uint8 TAG_AGENT = 3           # AGENT_<agent_index>, e.g. AGENT_2 .. AGENT_5

# Dimension of the kinematic state [x, y, vx, vy] that `covariance` is over (row-major 4x4).
uint8 STATE_DIM = 4

uint64 id                     # track id, unique within one source (ids of different sources are unrelated)
uint8 source                  # SOURCE_*
uint8 type                    # TYPE_*
uint8 sub_type                # SUB_TYPE_*
uint8 tag                     # TAG_*
uint8 agent_index             # n of AGENT_n when tag == TAG_AGENT, else 0

geometry_msgs/Point position  # box centre [m] (z = box centre height above the map datum)
float64 heading               # yaw of the box [rad], counter-clockwise from +x, in (-pi, pi]
geometry_msgs/Vector3 velocity  # [m/s] in the world frame (z unused, 0)
geometry_msgs/Vector3 size    # box length (x, along heading), width (y), height (z) [m], all > 0

# Covariance of the kinematic state [x, y, vx, vy], row-major 4x4 [m^2, m^2/s, m^2/s^2].
# All zeros means "unknown"; the fusion then uses its configured per-source noise.
float64[16] covariance

# Provenance of fused tracks (source == SOURCE_FUSED): the vehicle-side and the roadside track that
# fed this fused track at this frame (association is one-to-one per frame), NO_TRACK where that side
# did not contribute. Source tracks carry their own id on their side and NO_TRACK on the other.
# (Scalars rather than uint64[]: Fast CDR pads empty 8-byte sequences where other CDR readers,
# e.g. rosbags, do not, which breaks bag interoperability.)
uint64 NO_TRACK = 18446744073709551615
uint64 vehicle_track_id
uint64 roadside_track_id
