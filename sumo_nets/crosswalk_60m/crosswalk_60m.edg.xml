<?xml version="1.0" encoding="UTF-8"?>
<!-- written by sumo_nets/build.py -->
<edges>
    <edge id="WJ1" from="W" to="J1" priority="2" numLanes="1" speed="13.89" width="3.5" sidewalkWidth="1.2"/>
    <edge id="J1W" from="J1" to="W" priority="2" numLanes="1" speed="13.89" width="3.5" sidewalkWidth="1.2"/>
    <edge id="J1C" from="J1" to="C" priority="2" numLanes="1" speed="13.89" width="3.5" sidewalkWidth="1.2"/>
    <edge id="CJ1" from="C" to="J1" priority="2" numLanes="1" speed="13.89" width="3.5" sidewalkWidth="1.2"/>
    <edge id="CJ2" from="C" to="J2" priority="2" numLanes="1" speed="13.89" width="3.5" sidewalkWidth="1.2"/>
    <edge id="J2C" from="J2" to="C" priority="2" numLanes="1" speed="13.89" width="3.5" sidewalkWidth="1.2"/>
    <edge id="J2E" from="J2" to="E" priority="2" numLanes="1" speed="13.89" width="3.5" sidewalkWidth="1.2"/>
    <edge id="EJ2" from="E" to="J2" priority="2" numLanes="1" speed="13.89" width="3.5" sidewalkWidth="1.2"/>
</edges>
