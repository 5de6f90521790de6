# Change 109 on the quick start's main job: whole seed-hopper runs with and without the walls-only pass's row
# list, alternating (order 1 0 0 1), both on the config's threads (cpu_threads = 0: both cores).
for wr in 1 0 0 1; do
  WARPDEM_WALL_ROWS=$wr warpdem run /work/main/configs/hopper2d_seed.toml --out /tmp/u1/seed$wr --quiet > /dev/null 2>&1
  python3 -c "
import json; r=json.load(open('/tmp/u1/seed$wr/results.json')); p=r['perf']
print('WALL_ROWS=$wr', r['status'], 'steps', r['steps'], 'wall %.1f s' % p['wall_s'], 'us/step %.1f' % (p['wall_s']/r['steps']*1e6), 'rate %.3e' % p['particle_steps_per_s'], 'threads', p['cpu_threads'], p['force_pass'], 'Q', r['flow_rate']['mass_rate'] if r.get('flow_rate') else None)"
done
