"""tools: the design mathematics' command-line faces (design-gains, figures)."""
