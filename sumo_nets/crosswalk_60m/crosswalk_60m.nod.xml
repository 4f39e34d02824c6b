<?xml version="1.0" encoding="UTF-8"?>
<!-- written by sumo_nets/build.py -->
<nodes>
    <node id="W" x="0.0" y="0.0" type="dead_end"/>
    <node id="J1" x="40.0" y="0.0" type="priority"/>
    <node id="C" x="60.0" y="0.0" type="priority"/>
    <node id="J2" x="80.0" y="0.0" type="priority"/>
    <node id="E" x="200.0" y="0.0" type="dead_end"/>
</nodes>
