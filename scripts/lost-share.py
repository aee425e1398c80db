#!/usr/bin/env python3
"""How often the estimate is lost as the camera comes to a chamber: over the logs that
scripts/vision-seeds.sh wrote (OUT/seed-N-TAG-eE.jsonl, filter seeds E = 1..3 where they
exist), the share of chamber approaches (each chamber past the start) at which the live
estimate was more than 0.5 m off when the camera was 0.5 m before the entry mouth.
estimate/relocate.rs takes its prior odds of being lost from this.
    python3 scripts/lost-share.py OUT TAG SEED [SEED ...]
TAG without the -eE suffix (e.g. acc-gl for acc-gl-e1)."""
import json,csv,sys
d=sys.argv[1]; tag=sys.argv[2]; seeds=sys.argv[3:]
n=0; lost=0; errs=[]
for s in seeds:
  for e in (1,2,3):
    try: lines=open(f'{d}/seed-{s}-{tag}-e{e}.jsonl').readlines()
    except FileNotFoundError: continue
    T={int(r['frame']):float(r['chainage_m']) for r in csv.DictReader(open(f'{d}/seed-{s}/truth.csv'))}
    L=list(csv.DictReader(open(f'{d}/seed-{s}/truth_landmarks.csv')))
    entries=[float(r['chainage_m']) for r in L if r['kind']=='chamber' and float(r['chainage_m'])>1]
    P={}
    for line in lines:
        r=json.loads(line)
        if r['type']=='pose': P[r['frame']]=r['chainage_m']
    for m in entries:
        # first frame the camera is 0.5 m before the entry mouth
        fr=[f for f in sorted(T) if T[f]>=m-0.5]
        if not fr: continue
        f=fr[0]; err=P[f]-T[f]; n+=1; errs.append(abs(err)); lost+= abs(err)>0.5
print(f"{tag}: approaches {n}, estimate >0.5 m off at 0.5 m before the entry mouth: {lost} ({lost/n:.3f})")
