"""What a perch problem is and when it is solved: the vehicle, the scenario (how the plant differs from the
model), the surface and its perch point, the launch sets, the task's vocabulary and rules, the contact."""
