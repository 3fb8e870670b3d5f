"""The ego's five decisions, in the paper's order (Section III.B)."""

MAINTAIN = 0  # keep target speed and lane
ACCELERATE = 1  # target speed + speed_step (2 km/h)
BRAKE = 2  # target speed - speed_step
LANE_LEFT = 3  # lane change toward lane 0 (the leftmost lane)
LANE_RIGHT = 4  # lane change toward the shoulder lane (highest index)

NUM_ACTIONS = 5
ACTION_NAMES = ("maintain", "accelerate", "brake", "lane_left", "lane_right")
