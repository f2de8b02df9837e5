"""AR.Drone 2.0 vehicle client: AT commands, navdata, PaVE/H.264 video, closed-loop
primitives, safety, and the bus bridge. `drone_client.emulator` is a network-level
stand-in for the drone, for tests and development."""
