"""The CAN wire: the frame contract (auv.dbc, cantools), python-can bus construction, the embedded hub."""
