"""Column names of the V2X-Seq-TFD CSV files, in the dataset's order."""

#: Single-view trajectory CSV (vehicle-, infrastructure- and single-* trajectories).
VIEW_COLUMNS = ('city', 'timestamp', 'id', 'type', 'sub_type', 'tag', 'x', 'y', 'z',
                'length', 'width', 'height', 'theta', 'v_x', 'v_y', 'intersect_id')
#: Extra columns of the cooperative view (and of this project's ground truth).
COOP_EXTRA_COLUMNS = ('vic_tag', 'from_side', 'car_side_id', 'road_side_id')
COOP_COLUMNS = VIEW_COLUMNS + COOP_EXTRA_COLUMNS
#: Traffic-light CSV.
LIGHT_COLUMNS = ('city', 'timestamp', 'x', 'y', 'direction', 'lane_id', 'color_1', 'remain_1',
                 'color_2', 'remain_2', 'color_3', 'remain_3', 'intersect_id')
