"""rgocp.dynamics."""
