A rover explores a terrain of waypoints and analyses samples.

There are 3 actions defined in this domain:

"navigate" action: drives the rover from one waypoint to another. The precondition is that the rover is at the first waypoint and the two waypoints are linked. The effect is that the rover is at the second waypoint and no longer at the first.

"collect" action: picks up a sample at a waypoint. The precondition is that the rover is at the waypoint and the sample is there. The effect is that the rover has the sample and the sample is no longer at the waypoint.

"analyse" action: analyses a sample the rover has. The effect is that the sample is analysed.
