"""Identification: the robot and its slips fitted to a log, and the verdict on the fit."""
