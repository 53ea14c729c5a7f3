"""Reference implementations only the tests use: the stepped plant (``sim``) and plain-Python integrators
(``integrate``) the compiled paths are held to."""
