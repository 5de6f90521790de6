for lp in 1 0 0 1; do
  WARPDEM_LANE_PACK=$lp warpdem run /work/main/configs/hopper2d_seed.toml --out /tmp/u1/seed$lp --quiet > /dev/null 2>&1
  python3 -c "
import json; r=json.load(open('/tmp/u1/seed$lp/results.json')); p=r['perf']
print('LANE_PACK=$lp', r['status'], 'steps', r['steps'], 'wall %.1f s' % p['wall_s'], 'us/step %.1f' % (p['wall_s']/r['steps']*1e6), 'rate %.3e' % p['particle_steps_per_s'], 'threads', p['cpu_threads'], p['force_pass'], 'Q', r['flow_rate']['mass_rate'] if r.get('flow_rate') else None)"
done
