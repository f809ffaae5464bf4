"""Plants as pure models: the plant seam (one plant behind all drives), the single wheel of the
paper's eq. 1 and its friction law. The robot on the stairs is :mod:`stickslip_sim.stairs`."""
