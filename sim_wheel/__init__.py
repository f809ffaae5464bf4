"""stickslip."""
