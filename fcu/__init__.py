"""fcu: the flight-control unit and the thesis's mathematics (SO(3), laws, mixer, design)."""
