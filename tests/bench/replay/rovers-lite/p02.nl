You control a rover. There are 2 waypoints: wp1 and wp2, and 1 sample: rock1.
The rover is at wp2.
The rover can drive between wp1 and wp2, in both directions.
rock1 is at wp1.
Your goal is to park the rover.
The rover should be at wp2.
