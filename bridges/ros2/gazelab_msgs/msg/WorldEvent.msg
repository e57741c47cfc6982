# A change in the world the robot saw happen: an object "placed" in a container (its id in
# `container`) or "fallen" off the table (`container` empty). `t` is trial seconds.
float64 t
string kind
string landmark
string container
