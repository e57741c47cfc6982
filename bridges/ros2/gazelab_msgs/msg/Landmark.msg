# A simulator's ground truth: a landmark on the table (not held), its kind and true centre (m,
# gazelab's robot frame: x away from the robot, y to its left, z up, z = 0 on the table top).
string landmark
string kind
float64 x
float64 y
float64 z
