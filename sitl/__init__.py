"""sitl: the simulated plant (rigid body, motors, navigation errors) and its runners."""
