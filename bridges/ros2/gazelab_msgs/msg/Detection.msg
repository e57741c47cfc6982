# One landmark in the camera's view (robots/interface.py, Detection): its id, its kind
# ("object" or "container") and its centroid in pixels (u to the right, v down, the principal
# point at the image centre: the pinhole model of gazelab's robots/camera.py).
string landmark
string kind
float64 u
float64 v
