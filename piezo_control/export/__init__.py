"""Code export: the sampled ETSMC as plain C99 for a controller board."""
