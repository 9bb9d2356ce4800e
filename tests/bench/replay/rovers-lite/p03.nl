You control a rover. There are 3 waypoints: wp1, wp2 and wp3, and 1 sample: rock1.
The rover is at wp1.
The rover can drive between wp1 and wp2, and between wp2 and wp3, in both directions.
rock1 is at wp3.
Your goal is to analyse the sample and come home.
rock1 should be analysed, and the rover should be back at wp1.
