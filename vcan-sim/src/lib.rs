//! vcan-sim (to be written)
