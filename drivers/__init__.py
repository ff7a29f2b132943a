"""Host-side hardware backends: servo-bridge protocol, serial and CAN drivers."""
