"""rgocp.sequential."""
