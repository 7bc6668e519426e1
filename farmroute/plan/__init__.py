"""Plans: what each vehicle works in which order and direction, their evaluation and timeline."""
