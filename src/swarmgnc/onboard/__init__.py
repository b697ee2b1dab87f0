"""The onboard GNC as an API, usable outside the simulator with plain arrays (issue 11, item 5)."""
