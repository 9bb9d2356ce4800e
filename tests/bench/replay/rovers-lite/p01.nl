You control a rover. There are 4 waypoints: wp1, wp2, wp3 and wp4, and 2 samples: rock1 and soil1.
The rover is at wp1.
The rover can drive between wp1 and wp2, between wp2 and wp3, and between wp3 and wp4, in both directions.
rock1 is at wp3. soil1 is at wp4.
Your goal is to analyse the samples.
rock1 and soil1 should be analysed, and the rover should be at wp2.
