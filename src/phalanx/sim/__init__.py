"""The closed loop of the whole fleet as one vector field, and its integration with diffrax."""
