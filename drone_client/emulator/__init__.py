"""A network-level AR.Drone 2.0 stand-in: the drone's ports, AT rules, navdata, H.264
video of a synthetic room, and simple flight dynamics. For tests and development; it
imports nothing of the sim (docs/architecture.md, Layout)."""
