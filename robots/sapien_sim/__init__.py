"""The simulated robot (docs/architecture.md, 'Robots'): `world.World` is its physical world in SAPIEN 3 (CPU PhysX,
collision shapes only), with hands on minimum-jerk paths (`robots.minjerk`, shared with the kinematic driver); `driver` serves it on the bus."""
