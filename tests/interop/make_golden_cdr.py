import numpy as np
from rosbags.typesys import Stores, get_typestore, get_types_from_msg
ts = get_typestore(Stores.ROS2_JAZZY)
ts.register(get_types_from_msg(open('msgs/msg/ScaleEstimate.msg').read(), 'metriscope_msgs/msg/ScaleEstimate'))
T = lambda n: ts.types[n]
Time=T('builtin_interfaces/msg/Time'); Header=T('std_msgs/msg/Header')
h = Header(stamp=Time(sec=1700000000, nanosec=123456789), frame_id='camera_optical_frame')
msgs = {
 'string': ('std_msgs/msg/String', T('std_msgs/msg/String')(data='hello metriscope')),
 'image': ('sensor_msgs/msg/Image', T('sensor_msgs/msg/Image')(header=h, height=2, width=3, encoding='rgb8', is_bigendian=0, step=9, data=np.arange(18, dtype=np.uint8))),
 'camera_info': ('sensor_msgs/msg/CameraInfo', T('sensor_msgs/msg/CameraInfo')(header=h, height=256, width=320, distortion_model='plumb_bob', d=np.array([0.1,-0.2,0.001,0.002,0.0]), k=np.array([300.,0,160,0,301,128,0,0,1]), r=np.array([1.,0,0,0,1,0,0,0,1]), p=np.array([300.,0,160,0,0,301,128,0,0,0,1,0]), binning_x=0, binning_y=0, roi=T('sensor_msgs/msg/RegionOfInterest')(x_offset=1,y_offset=2,height=3,width=4,do_rectify=True))),
 'joint_state': ('sensor_msgs/msg/JointState', T('sensor_msgs/msg/JointState')(header=Header(stamp=Time(sec=5,nanosec=6), frame_id=''), name=['yaw','pitch','insertion','roll'], position=np.array([0.1,-0.2,0.05,0.3]), velocity=np.array([],dtype=np.float64), effort=np.array([],dtype=np.float64))),
 'point_cloud2': ('sensor_msgs/msg/PointCloud2', T('sensor_msgs/msg/PointCloud2')(header=h, height=1, width=1, fields=[T('sensor_msgs/msg/PointField')(name='x',offset=0,datatype=7,count=1), T('sensor_msgs/msg/PointField')(name='rgb',offset=4,datatype=7,count=1)], is_bigendian=False, point_step=8, row_step=8, data=np.array([0,0,128,63,1,2,3,255],dtype=np.uint8), is_dense=True)),
 'pose_stamped': ('geometry_msgs/msg/PoseStamped', T('geometry_msgs/msg/PoseStamped')(header=h, pose=T('geometry_msgs/msg/Pose')(position=T('geometry_msgs/msg/Point')(x=0.01,y=-0.02,z=0.03), orientation=T('geometry_msgs/msg/Quaternion')(x=0.0,y=0.0,z=0.7071067811865476,w=0.7071067811865476)))),
 'tf_message': ('tf2_msgs/msg/TFMessage', T('tf2_msgs/msg/TFMessage')(transforms=[T('geometry_msgs/msg/TransformStamped')(header=Header(stamp=Time(sec=7,nanosec=8), frame_id='base_link'), child_frame_id='yaw_link', transform=T('geometry_msgs/msg/Transform')(translation=T('geometry_msgs/msg/Vector3')(x=1.0,y=2.0,z=3.0), rotation=T('geometry_msgs/msg/Quaternion')(x=0.0,y=0.0,z=0.0,w=1.0)))])),
 'clock': ('rosgraph_msgs/msg/Clock', T('rosgraph_msgs/msg/Clock')(clock=Time(sec=42, nanosec=999999999))),
 'scale_estimate': ('metriscope_msgs/msg/ScaleEstimate', T('metriscope_msgs/msg/ScaleEstimate')(header=h, raw_ratio=0.5, scale=0.25, window=15, confidence=0.75, valid=True)),
}
for k,(tn,m) in msgs.items():
    print(k, ts.serialize_cdr(m, tn).hex())
