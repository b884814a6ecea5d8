#!/usr/bin/env python3
"""Fails when a crate's source files import each other in a circle (issue 40, item 4).

A file's imports are the `crate::a::b` and `super::x` paths in its code outside comments and
its `#[cfg(test)]` module, resolved to the longest module path that is a file of the crate;
a folder's mod.rs declaring its children does not count. Tarjan's strongly connected
components of that graph must all be single files. Run from the repository root.
"""
import re,os,sys,itertools
def modules(crate_src, crate):
    mods={}
    for root,_,files in os.walk(crate_src):
        for f in files:
            if not f.endswith('.rs'): continue
            p=os.path.join(root,f); rel=os.path.relpath(p,crate_src)[:-3]
            parts=rel.split(os.sep)
            if parts[-1] in ('mod','lib','main'): parts=parts[:-1]
            mods['::'.join(parts)]=p
    return mods
def deps(mods):
    g={}
    for m,p in mods.items():
        src=open(p).read()
        # drop comments and test modules
        src=re.sub(r'//[^\n]*','',src)
        i=src.find('#[cfg(test)]')
        if i!=-1: src=src[:i]
        out=set()
        for mm in re.finditer(r'crate::([a-z_][a-z0-9_:]*)',src):
            path=mm.group(1).split('::')
            for k in range(len(path),0,-1):
                cand='::'.join(path[:k])
                if cand in mods and cand!=m: out.add(cand); break
        # super:: paths
        for mm in re.finditer(r'\bsuper::([a-z_][a-z0-9_]*)',src):
            parent='::'.join(m.split('::')[:-1])
            cand=(parent+'::' if parent else '')+mm.group(1)
            if cand in mods and cand!=m: out.add(cand)
        g[m]=out
    return g
def cycles(g):
    res=[];idx={};low={};st=[];on=set();c=[0]
    sys.setrecursionlimit(10000)
    def sc(v):
        idx[v]=low[v]=c[0];c[0]+=1;st.append(v);on.add(v)
        for w in g.get(v,()):
            if w not in idx: sc(w);low[v]=min(low[v],low[w])
            elif w in on: low[v]=min(low[v],idx[w])
        if low[v]==idx[v]:
            comp=[]
            while True:
                w=st.pop();on.discard(w);comp.append(w)
                if w==v: break
            if len(comp)>1: res.append(sorted(comp))
    for v in g:
        if v not in idx: sc(v)
    return res
bad = False
for crate in ['ipc-types', 'sim-server', 'controller', 'trainer']:
    g = deps(modules(f'{crate}/src', crate))
    # a folder's mod.rs declares and re-exports its children: those edges are not imports
    for m in list(g):
        g[m] = {d for d in g[m] if not d.startswith(m + '::')}
    found = cycles(g)
    for c in found:
        print(f"import-cycles: {crate}: the files of modules {', '.join(c)} import each other in a circle; "
              "move the piece they share into a module below them", file=sys.stderr)
    bad = bad or bool(found)
    print(f"import-cycles: {crate}: {len(g)} modules, {'no circle' if not found else str(len(found)) + ' circle(s)'}")
sys.exit(1 if bad else 0)
