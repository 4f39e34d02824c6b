<?xml version="1.0" encoding="UTF-8"?>
<!-- written by sumo_nets/build.py -->
<connections>
    <crossing node="J1" edges="WJ1 J1W" priority="true" width="3.0"/>
    <crossing node="C" edges="J1C CJ1" priority="true" width="4.0"/>
    <crossing node="J2" edges="CJ2 J2C" priority="true" width="3.0"/>
</connections>
