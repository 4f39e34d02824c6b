<?xml version="1.0" encoding="UTF-8"?>

<!-- generated on 2026-12-14T17:49:24.089193+00:00 by Eclipse SUMO netconvert 1.28.0
<netconvertConfiguration xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/netconvertConfiguration.xsd">

    <input>
        <node-files value="/work/main/sumo_nets/crosswalk/crosswalk.nod.xml"/>
        <edge-files value="/work/main/sumo_nets/crosswalk/crosswalk.edg.xml"/>
        <connection-files value="/work/main/sumo_nets/crosswalk/crosswalk.con.xml"/>
    </input>

    <output>
        <output-file value="/work/main/sumo_nets/crosswalk/crosswalk.net.xml"/>
    </output>

    <processing>
        <offset.disable-normalization value="true"/>
    </processing>

    <junctions>
        <no-turnarounds value="true"/>
    </junctions>

    <pedestrian>
        <walkingareas value="true"/>
    </pedestrian>

</netconvertConfiguration>
-->

<net version="1.20" junctionCornerDetail="5" walkingareas="true" limitTurnSpeed="5.50" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/net_file.xsd">

    <location netOffset="0.00,0.00" convBoundary="0.00,0.00,200.00,0.00" origBoundary="0.00,0.00,200.00,0.00" projParameter="!"/>

    <edge id=":C_0" function="internal">
        <lane id=":C_0_0" index="0" disallow="pedestrian" speed="13.89" length="4.00" width="3.50" shape="122.00,1.75 118.00,1.75"/>
    </edge>
    <edge id=":C_1" function="internal">
        <lane id=":C_1_0" index="0" disallow="pedestrian" speed="13.89" length="4.00" width="3.50" shape="118.00,-1.75 122.00,-1.75"/>
    </edge>
    <edge id=":C_c0" function="crossing" crossingEdges="CW WC">
        <lane id=":C_c0_0" index="0" allow="pedestrian" speed="2.78" length="7.00" width="4.00" shape="120.00,3.50 120.00,-3.50" outlineShape="118.00,3.50 118.00,-3.50 122.00,-4.10 122.00,-4.70 118.00,-4.70 118.00,-3.50 122.00,-3.50 122.00,3.50"/>
    </edge>
    <edge id=":C_w0" function="walkingarea">
        <lane id=":C_w0_0" index="0" allow="pedestrian" speed="2.78" length="2.73" width="4.00" shape="122.00,3.50 118.00,3.50 118.00,4.70 122.00,4.70 122.00,3.50"/>
    </edge>
    <edge id=":C_w1" function="walkingarea">
        <lane id=":C_w1_0" index="0" allow="pedestrian" speed="2.78" length="2.73" width="4.00" shape="122.00,-3.50 122.00,-4.70 118.00,-4.70 118.00,-3.50 122.00,-3.50"/>
    </edge>
    <edge id=":E_w0" function="walkingarea">
        <lane id=":E_w0_0" index="0" allow="pedestrian" speed="2.78" length="8.20" width="1.20" shape="200.00,3.50 200.00,4.70 200.00,-4.70 200.00,-3.50"/>
    </edge>
    <edge id=":W_w0" function="walkingarea">
        <lane id=":W_w0_0" index="0" allow="pedestrian" speed="2.78" length="8.20" width="1.20" shape="0.00,-3.50 0.00,-4.70 0.00,4.70 0.00,3.50"/>
    </edge>

    <edge id="CE" from="C" to="E" priority="2">
        <lane id="CE_0" index="0" allow="pedestrian" speed="13.89" length="78.00" width="1.20" shape="122.00,-4.10 200.00,-4.10"/>
        <lane id="CE_1" index="1" disallow="pedestrian" speed="13.89" length="78.00" width="3.50" shape="122.00,-1.75 200.00,-1.75"/>
    </edge>
    <edge id="CW" from="C" to="W" priority="2">
        <lane id="CW_0" index="0" allow="pedestrian" speed="13.89" length="118.00" width="1.20" shape="118.00,4.10 0.00,4.10"/>
        <lane id="CW_1" index="1" disallow="pedestrian" speed="13.89" length="118.00" width="3.50" shape="118.00,1.75 0.00,1.75"/>
    </edge>
    <edge id="EC" from="E" to="C" priority="2">
        <lane id="EC_0" index="0" allow="pedestrian" speed="13.89" length="78.00" width="1.20" shape="200.00,4.10 122.00,4.10"/>
        <lane id="EC_1" index="1" disallow="pedestrian" speed="13.89" length="78.00" width="3.50" shape="200.00,1.75 122.00,1.75"/>
    </edge>
    <edge id="WC" from="W" to="C" priority="2">
        <lane id="WC_0" index="0" allow="pedestrian" speed="13.89" length="118.00" width="1.20" shape="0.00,-4.10 118.00,-4.10"/>
        <lane id="WC_1" index="1" disallow="pedestrian" speed="13.89" length="118.00" width="3.50" shape="0.00,-1.75 118.00,-1.75"/>
    </edge>

    <junction id="C" type="priority" x="120.00" y="0.00" incLanes="EC_0 EC_1 WC_0 WC_1 :C_w0_0" intLanes=":C_0_0 :C_1_0 :C_c0_0" shape="122.00,4.70 122.00,-4.70 118.00,-4.70 118.00,4.70">
        <request index="0" response="100" foes="100" cont="0"/>
        <request index="1" response="100" foes="100" cont="0"/>
        <request index="2" response="000" foes="011" cont="0"/>
    </junction>
    <junction id="E" type="dead_end" x="200.00" y="0.00" incLanes="CE_0 CE_1" intLanes="" shape="200.00,0.00 200.00,-4.70 200.00,0.00"/>
    <junction id="W" type="dead_end" x="0.00" y="0.00" incLanes="CW_0 CW_1" intLanes="" shape="0.00,0.00 0.00,4.70 0.00,0.00"/>

    <connection from="EC" to="CW" fromLane="1" toLane="1" via=":C_0_0" dir="s" state="m"/>
    <connection from="WC" to="CE" fromLane="1" toLane="1" via=":C_1_0" dir="s" state="m"/>

    <connection from=":C_0" to="CW" fromLane="0" toLane="1" dir="s" state="M"/>
    <connection from=":C_1" to="CE" fromLane="0" toLane="1" dir="s" state="M"/>

    <connection from=":C_c0" to=":C_w1" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":C_w0" to=":C_c0" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":C_w0" to="CW" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from="EC" to=":C_w0" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":C_w1" to="CE" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from="WC" to=":C_w1" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":E_w0" to="EC" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from="CE" to=":E_w0" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":W_w0" to="WC" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from="CW" to=":W_w0" fromLane="0" toLane="0" dir="s" state="M"/>
</net>
