<?xml version="1.0" encoding="UTF-8"?>
<!-- West-east is the major road (priority 3), north-south the minor one (priority 1).
     One 3.5 m lane per direction (50 km/h), a 1.2 m sidewalk on each side (lane index 0). -->
<edges>
    <edge id="WC" from="W" to="C" priority="3" numLanes="1" speed="13.89" width="3.5" sidewalkWidth="1.2"/>
    <edge id="CW" from="C" to="W" priority="3" numLanes="1" speed="13.89" width="3.5" sidewalkWidth="1.2"/>
    <edge id="EC" from="E" to="C" priority="3" numLanes="1" speed="13.89" width="3.5" sidewalkWidth="1.2"/>
    <edge id="CE" from="C" to="E" priority="3" numLanes="1" speed="13.89" width="3.5" sidewalkWidth="1.2"/>
    <edge id="NC" from="N" to="C" priority="1" numLanes="1" speed="13.89" width="3.5" sidewalkWidth="1.2"/>
    <edge id="CN" from="C" to="N" priority="1" numLanes="1" speed="13.89" width="3.5" sidewalkWidth="1.2"/>
    <edge id="SC" from="S" to="C" priority="1" numLanes="1" speed="13.89" width="3.5" sidewalkWidth="1.2"/>
    <edge id="CS" from="C" to="S" priority="1" numLanes="1" speed="13.89" width="3.5" sidewalkWidth="1.2"/>
</edges>
