"""The robot firmware: GBP shared reference frame + behaviours. Imports protocol/ only."""
