"""The MAVLink vehicle as small sans-IO parts and a short dispatcher (`vehicle.MavlinkVehicle`)."""
