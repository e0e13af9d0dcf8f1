"""rgocp.ocp."""
