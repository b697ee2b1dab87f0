"""Navigation filters: attitude and position/velocity complementary filters, wheel odometry fusion."""
