"""Grid-world Roomba simulator: maps, percepts and the six strategies of Tîrnăucă et al. 2016."""
