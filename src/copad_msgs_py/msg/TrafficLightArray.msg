# All traffic-light states of the intersection at header.stamp.
std_msgs/Header header
TrafficLight[] lights
