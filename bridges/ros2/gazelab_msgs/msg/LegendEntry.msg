# An image frame's legend: landmark `landmark` wears hue `hue` (degrees) in the picture.
string landmark
string kind
float64 hue
