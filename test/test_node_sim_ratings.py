"""sim_node as a real process: the ``sim_node: gear`` diagnostic counts torque-rating events."""

from diagnostic_msgs.msg import DiagnosticArray
from ros_harness import level_of, NodeProcess, Probe
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger


def test_gear_diagnostic_warns_then_errors_with_counts_and_a_ratcheting_fault(tmp_path):
    # Article gear (J_i 1.41, J_o 0.28 kg·m², no motor torque): a load T_l accelerates
    # both inertias, so the mesh carries about J_i/(J_i + J_o)·T_l = 0.83·T_l plus ringing.
    # 10 N·m: 8.3 N·m, above the 5 N·m repeated peak, below the 50 N·m momentary peak;
    # 200 N·m: beyond the 60 N·m ratcheting torque.
    probe = Probe('test_sim_ratings_probe')
    node = NodeProcess('sim_node', [
        '-r', '__ns:=/ratings', '-p', 'diagnostics_rate:=10.0', '-p', 'command_timeout:=5.0',
        '-p', 'gear.rated_torque:=1.0', '-p', 'gear.repeated_peak_torque:=5.0',
        '-p', 'gear.momentary_peak_torque:=50.0', '-p', 'gear.ratcheting_torque:=60.0',
        '-p', 'gear.ratcheting_fault:=true'], log_dir=tmp_path)
    gear = probe.collect(DiagnosticArray, '/diagnostics', lambda m: [
        (level_of(st), st.message, {v.key: v.value for v in st.values})
        for st in m.status if st.name == 'sim_node: gear'])
    flat = lambda: [x for arr in gear for x in arr]   # noqa: E731
    try:
        probe.wait_publishers('/ratings/joint_states')
        load = probe.node.create_publisher(Float64, '/ratings/load_torque_plain', 10)
        probe.spin_until(lambda: probe.node.count_subscribers('/ratings/load_torque_plain')
                         >= 1, 10.0, 'load subscription')
        probe.spin_until(lambda: any(lv == 0 for lv, _, _ in flat()), 20.0, 'gear OK first')
        assert all(kv['torque_rating_level'] == 'OK' for lv, _, kv in flat())
        load.publish(Float64(data=10.0))
        probe.spin_until(lambda: any(lv == 1 for lv, _, _ in flat()), 20.0, 'gear WARN')
        lv, msg, kv = next(x for x in flat() if x[0] == 1)
        assert int(kv['repeated_peak_exceedances']) >= 1 and 'repeated peak' in msg
        assert int(kv['periods_above_rated']) >= 1 and kv['momentary_peak_events'] == '0'
        load.publish(Float64(data=200.0))
        probe.spin_until(lambda: any(lv == 2 for lv, _, _ in flat()), 20.0, 'gear ERROR')
        lv, msg, kv = next(x for x in flat() if x[0] == 2)
        assert int(kv['ratcheting_events']) >= 1 and int(kv['momentary_peak_events']) >= 1
        assert kv['ratcheting_fault'] == 'True' and 'ratcheting fault' in msg
        # Faulted: a motor command is not applied.
        cmd = probe.node.create_publisher(JointState, '/ratings/joint_commands', 10)
        diags = probe.collect(DiagnosticArray, '/diagnostics', lambda m: [
            {v.key: v.value for v in st.values} for st in m.status
            if st.name == 'sim_node: command'])
        probe.spin_until(lambda: probe.node.count_subscribers('/ratings/joint_commands') >= 1,
                         10.0, 'command subscription')
        timer = probe.node.create_timer(0.01, lambda: cmd.publish(
            JointState(name=['input_joint'], effort=[1.0])))
        probe.spin_until(lambda: any(kv.get('motor_command_Nm') == '1' for arr in diags
                                     for kv in arr), 20.0, 'command seen while faulted')
        seen = [kv for arr in diags for kv in arr if kv.get('motor_command_Nm') == '1']
        assert all(float(kv['applied_motor_torque_Nm']) == 0.0 for kv in seen[1:])
        probe.node.destroy_timer(timer)
        # ~/reset clears the counts and the fault.
        load.publish(Float64(data=0.0))
        probe.spin_until(lambda: any(kv.get('load_torque_Nm') == '0' for arr in diags[-3:]
                                     for kv in arr), 20.0, 'load back at 0')
        client = probe.node.create_client(Trigger, '/ratings/sim_node/reset')
        probe.spin_until(client.service_is_ready, 10.0, 'reset service')
        n = len(gear)
        assert probe.call(client.call_async(Trigger.Request())).success
        # The held 1 N·m command applies again (T_g about 13 N·m): WARN, no longer ERROR.
        probe.spin_until(lambda: any(x[0] < 2 and x[2]['ratcheting_events'] == '0'
                                     and x[2]['ratcheting_fault'] == 'False'
                                     for arr in gear[n:] for x in arr), 20.0,
                         'fault and counts cleared by the reset')
        assert node.alive()
    finally:
        node.stop()
        probe.close()
