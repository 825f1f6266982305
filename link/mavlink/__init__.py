"""The MAVLink wire: message signing and .tlog recording."""
