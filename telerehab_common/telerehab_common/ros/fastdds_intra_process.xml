<?xml version="1.0" encoding="UTF-8" ?>
<!-- The participant of a telerehab process with the intra-process path on
     (telerehab_common/ros/intra.py): its readers do not match its own writers, so DDS
     carries only what leaves the process; the graph API still lists every endpoint. -->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="telerehab_intra_process" is_default_profile="true">
    <rtps>
      <propertiesPolicy>
        <properties>
          <property>
            <name>fastdds.ignore_local_endpoints</name>
            <value>true</value>
          </property>
        </properties>
      </propertiesPolicy>
    </rtps>
  </participant>
</profiles>
