"""What runs on a boat: the per-boat guidance daemon, the site and team configuration, the
geo frame and their errors. Imports ``guidance`` and nothing else of ours (DESIGN sec. 1)."""
