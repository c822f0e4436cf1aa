# fusion_node for the letter's runs: quadratic least-squares fit of a1(x) through the five stations.
/**:
  ros__parameters:
    axial_fit: quadratic
    max_age: 0.5
