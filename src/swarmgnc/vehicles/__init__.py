"""Plant models: the quadrotor 6-DOF with rotors, motors and drag; ground robots; wind and fan fields."""
