"""Core: what every layer uses and that knows nothing of robots: declared fields, pytree
helpers, the algebra of both array layouts, random streams, and the caches of compiled
programs."""
