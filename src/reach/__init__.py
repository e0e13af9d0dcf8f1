"""rgocp.reach."""
