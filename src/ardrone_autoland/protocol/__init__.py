"""Sans-IO codecs for the AR.Drone 2.0 wire protocol: stdlib and errors only."""
