"""Controllers: quadrotor backstepping and cascaded PID, the mixer, ground-robot backstepping, Kanayama and PID."""
