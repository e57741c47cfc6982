"""The kinematic robot (docs/robot-driver.md): the SAPIEN world's rules without a physics engine
(`world.KinematicWorld`), served on the bus by `driver.KinematicSimService`; for fast tests, and
the worked example of a driver."""
