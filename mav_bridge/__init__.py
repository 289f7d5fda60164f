"""usv-intercept I/O shell: the per-boat daemon, configuration, and the command line."""
