"""``autarep reproduce`` (``run``): the paper's Table 1 and its figures (``figures``), the delay
margin (``delay_margin``) and what a rate costs (``rates``), all from independent simulated
runs."""
